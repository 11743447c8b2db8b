"""Contract tests of every installed plugin (collected by ``pytest --dqverify-conformance``)."""

import pytest

from dqverify.plugins import discover, load
from dqverify.testing import DynamicsContract, QuantizerContract

_DYN = [p.name for p in discover("dqverify.dynamics")]
_QUANT = [p.name for p in discover("dqverify.quantizers")]
_CHOOSE = [p.name for p in discover("dqverify.choosers")]


def _run(contract_cls, name):
    case = type(f"{contract_cls.__name__}_{name}", (contract_cls,), {"plugin": name})()
    for attr in dir(case):
        if attr.startswith("test_"):
            getattr(case, attr)()


@pytest.mark.parametrize("name", _DYN)
def test_dynamics_plugin(name):
    _run(DynamicsContract, name)


@pytest.mark.parametrize("name", _QUANT)
def test_quantizer_plugin(name):
    _run(QuantizerContract, name)


@pytest.mark.parametrize("name", _CHOOSE)
def test_chooser_plugin(name):
    load("dqverify.choosers", name)  # the loader checks the contract (from_spec)
