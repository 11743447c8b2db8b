import numpy as np

from dqverify.plugins import load
from dqverify.testing import DynamicsContract


class TestUnicycleContract(DynamicsContract):
    plugin = "unicycle"


def test_rhs_values():
    import casadi as ca
    plug = load("dqverify.dynamics", "unicycle")
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u", 2)
    f = ca.Function("f", [x, u], [ca.vertcat(*plug.rhs(x, u, {"k": 2.0}))])
    y = np.asarray(f([0.0, 0.0, np.pi / 2], [1.0, 0.3])).ravel()
    assert np.allclose(y, [0.0, 2.0, 0.3], atol=1e-12)
