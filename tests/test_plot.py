"""Pictures (dqverify.io.plot): every plot shows the winning domain, axis labels from the state
names, a title naming the projection, a legend entry for every set and the start; it can be
redrawn from a run's folder without solving again, as PNG or SVG, on any two coordinates."""
from pathlib import Path

import numpy as np
import pytest

import dqverify as dq
from dqverify.cli import main
from dqverify.io.plot import plot_data, plot_data_from_folder, render

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"


def _texts(fig):
    ax = fig.axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    return ax.get_xlabel(), ax.get_ylabel(), ax.get_title(), legend


def _not_blank(png: Path) -> float:
    import matplotlib.image as mpimg
    img = mpimg.imread(png)
    return float(np.std(img[..., :3]))


def _check(fig, problem, dims, png):
    xl, yl, title, legend = _texts(fig)
    names = problem.system.state_names
    assert (xl, yl) == (names[dims[0]], names[dims[1]])
    assert f"projection on ({names[dims[0]]}, {names[dims[1]]})" in title
    assert any(t.startswith(("winning domain", "winning states")) for t in legend), legend
    for s in problem.sets:
        assert any(t.split(" (")[0] == s for t in legend), (s, legend)
    if problem.initial is not None:
        assert "start" in legend
    assert _not_blank(png) > 0.05


@pytest.mark.parametrize("spec", ["integrator_patrol_dynamic.toml",
                                  pytest.param("unicycle_reach.toml", marks=pytest.mark.e2e)])
def test_the_plot_shows_the_domain_labels_and_every_set(tmp_path, spec):
    out = tmp_path / "o"
    assert main(["verify", str(SPECS / spec), "--out", str(out), "-q", "--plot"]) in (0, 1)
    sol_problem = dq.load_spec(SPECS / spec)
    data = plot_data_from_folder(out)
    fig = render(data, tmp_path / "again.png")
    _check(fig, sol_problem, (0, 1), tmp_path / "again.png")
    assert (out / "plot.png").exists()


def test_the_winning_domain_is_the_controllers(tmp_path):
    """The shaded fraction per pixel is the share of winning cells above it: on a 2-D grid it
    is the domain itself."""
    from dqverify.io.plot import _domain_image
    sol = dq.solve(dq.load_spec(SPECS / "integrator_ordering.toml"), simulate=False)
    ea, eb, frac = _domain_image(sol.grid, sol.controller.domain, 0, 1)
    assert frac.sum() == sol.controller.domain_size and set(np.unique(frac)) <= {0.0, 1.0}
    assert len(ea) == sol.grid.npts[0] + 1 and len(eb) == sol.grid.npts[1] + 1
    fig = render(plot_data(sol), tmp_path / "p.svg")
    assert (tmp_path / "p.svg").read_text().lstrip().startswith("<?xml")
    assert any(t.startswith("winning domain") for t in _texts(fig)[3])


def test_plot_a_folder_on_other_coordinates_and_bad_dims(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["verify", str(SPECS / "unicycle_reach.toml"), "--out", str(out), "-q"]) == 0
    assert not (out / "plot.png").exists()
    assert main(["plot", str(out), "--plot-dims", "x,theta", "--plot-format", "svg"]) == 0
    assert (out / "plot.svg").exists() and "wrote" in capsys.readouterr().out
    names = dq.load_spec(SPECS / "unicycle_reach.toml").system.state_names
    assert names[2] == "theta"
    assert main(["plot", str(out), "--plot-dims", "x,nope"]) == 2
    assert "no state coordinate" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "missing")]) == 2
    assert "no report.json" in capsys.readouterr().err


@pytest.mark.e2e
@pytest.mark.parametrize("spec", ["vehicle_reach_avoid.toml", "dcdc_safety.toml",
                                  "vehicle_patrol_uniform.toml", "vehicle_patrol_zoom.toml",
                                  "aircraft_landing.toml"])
def test_reference_specs_plot_their_winning_domains(tmp_path, spec):
    out = tmp_path / "o"
    assert main(["verify", str(SPECS / spec), "--out", str(out), "-q", "--plot"]) in (0, 1)
    problem = dq.load_spec(SPECS / spec)
    fig = render(plot_data_from_folder(out), tmp_path / "again.png")
    _check(fig, problem, (0, 1), out / "plot.png")


def test_the_chosen_input_colours_a_2d_domain(tmp_path, capsys):
    """--plot-input: on a 2-D grid the winning cells are coloured by the input applied first;
    the colour image holds exactly the domain's cells with the controller's inputs; a 3-D
    system is refused with the reason (exit 2)."""
    out = tmp_path / "o"
    spec = ROOT / "examples" / "double_integrator.toml"
    assert main(["verify", str(spec), "--out", str(out), "-q", "--plot-input", "a"]) == 0
    data = plot_data_from_folder(out)
    won = ~np.isnan(data.chosen[:, 0])
    assert np.array_equal(won, data.domain) and won.sum() == 3152
    assert set(np.unique(data.chosen[won, 0])) <= set(np.arange(-1, 1.01, 0.25))
    fig = render(data, tmp_path / "i.png", show_input=0)
    assert any("coloured by" in t for t in _texts(fig)[3])
    assert main(["verify", str(SPECS / "unicycle_reach.toml"), "--out", str(tmp_path / "u"),
                 "-q", "--plot-input", "0"]) == 2
    assert "two state coordinates" in capsys.readouterr().err


def test_a_one_dimensional_system_is_told_before_any_work(tmp_path, capsys):
    spec = tmp_path / "one.toml"
    spec.write_text("""
name = "one"
[system]
states = ["x"]
inputs = ["u"]
[system.dynamics]
x = "u"
[sampling]
tau = 0.5
[state_space]
lower = [0]
upper = [1]
eta = [0.1]
[input_space]
lower = [-1]
upper = [1]
eta = [0.5]
[growth_bound]
kind = "auto"
[sets.goal]
boxes = [[[0.8, 1.0]]]
[specification]
formula = "F goal"
initial = [0.1]
""")
    assert main(["verify", str(spec), "--out", str(tmp_path / "o"), "--plot"]) == 2
    assert "a plot draws two state coordinates" in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.json").exists()
