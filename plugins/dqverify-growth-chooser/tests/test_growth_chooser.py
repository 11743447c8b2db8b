from pathlib import Path

from dqverify.testing import ChooserContract

SPEC = Path(__file__).resolve().parents[3] / "specs" / "integrator_patrol_growth.toml"


class TestGrowthChooserContract(ChooserContract):
    plugin = "growth"
    spec = SPEC


def test_regions_leave_room_for_a_step():
    from dqverify.plugins import load
    from dqverify.io.spec import load_spec
    p = load_spec(SPEC)
    ch = load("dqverify.choosers", "growth").from_spec(p)
    half = (ch.s0_hi - ch.s0_lo) / 2
    # integrator: |f| <= 0.5 per coordinate, tau = 0.5, r = the cell half-width 0.05
    assert abs(half[0] - 2.5 * (0.25 + 0.05 + 0.15)) < 1e-6
