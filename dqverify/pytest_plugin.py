"""pytest plugin (entry point ``pytest11``): ``pytest --dqverify-conformance``.

With the option, pytest also collects :mod:`dqverify._conformance`, which runs the contract
tests of :mod:`dqverify.testing` against every installed plugin: each dynamics and quantizer
plugin through its contract class, each chooser through the loader's contract check. A
plugin that breaks its contract fails with the contract's message.
"""

from pathlib import Path


def pytest_addoption(parser):
    parser.addoption("--dqverify-conformance", action="store_true", default=False,
                     help="run dqverify's contract tests against every installed plugin")


def pytest_configure(config):
    if config.getoption("dqverify_conformance"):
        config.args.append(str(Path(__file__).with_name("_conformance.py")))
