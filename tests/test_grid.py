import numpy as np
from hypothesis import given, strategies as st

from dqverify.abstractions.grid import UniformGrid, llround


def test_scots_vehicle_grid():
    g = UniformGrid.scots([0, 0, -3.5], [10, 10, 3.5], [0.2, 0.2, 0.2])
    assert g.npts.tolist() == [51, 51, 35]
    assert g.size == 91035
    assert np.allclose(g.first, [0, 0, -3.4]) and np.allclose(g.last, [10, 10, 3.4])


def test_scots_dcdc_grid():
    g = UniformGrid.scots([1.15, 5.45], [1.55, 5.85], [2 / 4000, 2 / 4000])
    assert g.npts.tolist() == [800, 799]
    assert g.size == 639200
    assert g.first[0] == 2301 * 0.0005 and g.first[1] == 10901 * 0.0005


def test_scots_input_grids():
    assert UniformGrid.scots([-1, -1], [1, 1], [0.3, 0.3]).npts.tolist() == [7, 7]
    gi = UniformGrid.scots([0.99], [2.1], [1.0])
    assert gi.centres().ravel().tolist() == [1.0, 2.0]


@given(st.floats(-1e6, 1e6))
def test_llround_is_c_rounding(v):
    r = llround(v)
    assert abs(v - r) <= 0.5
    if abs(v - r) == 0.5:
        assert abs(r) > abs(v)  # half away from zero


@given(st.integers(0, 91034))
def test_locate_inverts_centres(i):
    g = UniformGrid.scots([0, 0, -3.5], [10, 10, 3.5], [0.2, 0.2, 0.2])
    c = g.centres([i])
    assert g.locate(c)[0] == i
    assert g.locate(c + 0.0999 * g.eta)[0] == i


def test_locate_outside():
    g = UniformGrid.scots([0, 0], [1, 1], [0.5, 0.5])
    assert g.locate([[2.0, 0.0]])[0] == -1
    assert g.locate([[-0.3, 0.0]])[0] == -1


from dqverify.abstractions.sets import Box, NamedSet, TOUCH_MARGIN  # noqa: E402


@given(st.lists(st.tuples(st.floats(-1, 11), st.floats(0, 4)), min_size=3, max_size=3),
       st.booleans())
def test_set_masks_match_their_definition(iv, anyz):
    g = UniformGrid.scots([0, 0, -1], [10, 5, 1], [0.5, 0.25, 0.4])
    lo = [a for a, w in iv]
    hi = [a + w for a, w in iv]
    if anyz:
        lo[2], hi[2] = -np.inf, np.inf
    s = NamedSet("s", (Box(tuple(lo), tuple(hi)),))
    X = g.centres()
    h = g.eta / 2
    fin = np.isfinite(lo)
    inner = np.all(np.where(fin, np.array(lo) <= X - h, True) & np.where(fin, X + h <= np.array(hi), True), axis=1)
    c = h + TOUCH_MARGIN
    outer = np.all((np.array(lo) - c <= X) & (X <= np.array(hi) + c), axis=1)
    assert np.array_equal(s.inner(g), inner)
    assert np.array_equal(s.outer(g), outer)
