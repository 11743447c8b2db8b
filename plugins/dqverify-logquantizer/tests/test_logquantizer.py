from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify.testing import QuantizerContract, quantizer_params

SPEC = Path(__file__).resolve().parents[3] / "specs" / "contracting_reach_log.toml"


class TestLogQuantizerContract(QuantizerContract):
    plugin = "log"
    params = {"growth": 1.5}


def test_relative_error_and_dead_zone():
    from dqverify_logquantizer import LogQuantizer
    q = LogQuantizer([0.02], 19, growth=1.3)
    z = np.linspace(-q.range[0], q.range[0], 20001)[:, None]
    out = q(z)
    far = np.abs(z[:, 0]) > q.dead_zone[0] / (1 - 1e-9)
    rel = np.abs(out[far, 0] - z[far, 0]) / np.abs(z[far, 0])
    assert rel.max() <= q.delta * (1 + 1e-9)  # |q(z) - z| <= δ |z| outside the dead zone
    assert np.all(out[~far, 0] == 0)
    assert np.all(out[:, 0] * z[:, 0] >= 0)  # sign kept


def test_bad_parameters_are_refused():
    from dqverify_logquantizer import LogQuantizer
    for kw in ({"growth": 1.0}, {"growth": 0.5}):
        with pytest.raises(ValueError, match="growth"):
            LogQuantizer([0.1], 5, **kw)
    with pytest.raises(ValueError, match="M"):
        LogQuantizer([0.1], 0)


def test_spec_verified(tmp_path):
    """The spec this plugin drives: log cells, reach around a block, all checks pass."""
    from dqverify.testing import verify_spec
    rc, rep = verify_spec(SPEC, tmp_path)
    assert rc == 0
    assert rep["states"] == 39 * 39 and rep["simulation"]["ok"]
    assert rep["model_check"]["holds"]


@given(quantizer_params(), st.floats(1.05, 3.0))
@settings(max_examples=40, deadline=None)
def test_conditions_on_many_parameters(qp, growth):
    """Conditions (i)-(iii) hold for any step, number of levels and growth factor."""
    from dqverify.abstractions.quantizer import check_conditions
    from dqverify_logquantizer import LogQuantizer
    check_conditions(LogQuantizer(*qp, growth=growth))
