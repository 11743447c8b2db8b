"""Pictures of a solution: the sets, the winning domain, the regions of a dynamic model, the
guide path and the closed-loop trajectory, projected on two state coordinates.

What is drawn comes from one record, :class:`PlotData`, built either from a solution in memory
(:func:`plot_data`) or from the files a run wrote (:func:`plot_data_from_folder`: report.json,
controller.npz, trajectory.csv, regions.json), so ``dqverify plot OUTDIR`` redraws a picture
without solving again. :func:`render` draws it:

* axes labelled with the state names, a title naming the spec, the formula and the projection;
* the **winning domain**: on a uniform grid, per pixel of the two plotted coordinates, the
  fraction of the cells above it (over the other coordinates) that are winning; on a dynamic
  model, the centres of the winning states;
* every set of the spec with a legend entry (excluded sets black), the start and the end of the
  trajectory; the legend sits beside the axes, never over the trajectory;
* the regions of a dynamic model, coloured by μ;
* optionally (``--plot-input a``) the winning domain coloured by the input the controller
  applies first in each cell, on a 2-D uniform grid.

PNG or SVG, by the file's suffix or ``fmt``. matplotlib is imported only here.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DQVerifyError
from .files import atomic_path

__all__ = ["PlotData", "plot_data", "plot_data_from_folder", "render", "plot_solution",
           "parse_dims"]


@dataclass
class PlotData:
    """What a picture shows. ``domain`` (N,) bool over ``grid``'s cells (uniform) or
    ``domain_points`` (P, n) the centres of winning states (dynamic); ``regions`` the dynamic
    model's regions (lo, hi, μ); ``states`` (T, n) the closed loop; ``path`` (K, ≥2) the guide
    path."""

    problem: object
    grid: object = None
    domain: np.ndarray | None = None
    domain_points: np.ndarray | None = None
    regions: tuple = ()
    states: np.ndarray | None = None
    path: np.ndarray | None = None
    states_count: int = 0
    #: (N, m) the input the controller chooses per cell (NaN where none; uniform grids)
    chosen: np.ndarray | None = None


def plot_data(sol, traj=None, path=None) -> PlotData:
    """The :class:`PlotData` of a solution in memory."""
    dm = sol.dynamic_model
    ctrl = sol.controller
    regions, points = (), None
    if dm is not None:
        regions = tuple((np.asarray(r.lo), np.asarray(r.hi), float(r.mu)) for r in dm.regions)
        points = np.asarray(dm.centres)[np.asarray(ctrl.domain, bool)]
    path = sol.guide_path if path is None else path
    return PlotData(sol.problem, sol.grid, None if dm is not None else np.asarray(ctrl.domain),
                    points, regions, None if traj is None or not len(traj.states)
                    else np.asarray(traj.states), path,
                    int(dm.n_states if dm is not None else sol.grid.size),
                    None if dm is not None else _chosen(ctrl))


def _chosen(ctrl):
    """(N, m) the input a run starting in each cell applies first (NaN where none)."""
    if ctrl.automaton is not None or ctrl.grid is None:
        return None
    N = ctrl.grid.size
    first = np.full(N, -1, np.int64)
    for k in np.flatnonzero(np.asarray(ctrl.initial, bool)):
        pick = (first < 0) & np.asarray(ctrl.winning[k], bool)
        first[pick] = np.asarray(ctrl.choice[k])[pick]
    U = np.asarray(ctrl.inputs, float)
    out = np.full((N, U.shape[1]), np.nan)
    out[first >= 0] = U[first[first >= 0]]
    return out


def plot_data_from_folder(out, problem=None) -> PlotData:
    """The :class:`PlotData` of the files a run wrote into ``out`` (report.json,
    controller.npz, and trajectory.csv / regions.json where present); ``problem``: the spec
    (default: the file report.json names, parsed again)."""
    from ..games.controller import Controller  # deferred: the controller file's reader
    from .spec import load_spec  # deferred: a plot of a folder reads its spec again
    out = Path(out)
    rep_file = out / "report.json"
    if not rep_file.exists():
        raise DQVerifyError(f"{out}: no report.json here (the output folder of a dqverify "
                            "verify run is expected)")
    try:
        rep = json.loads(rep_file.read_text())
    except (OSError, ValueError) as e:
        raise DQVerifyError(f"{rep_file}: not a readable report ({e})") from None
    if problem is None:
        spec = rep.get("file")
        if not spec or not Path(spec).exists():
            raise DQVerifyError(f"{rep_file}: the spec it names ({spec!r}) is not there; "
                                "pass it with --spec")
        problem = load_spec(spec)
    ctrl = Controller.load(out / "controller.npz")
    regions, points, grid, domain, count = (), None, ctrl.grid, None, 0
    chain = getattr(ctrl, "chain", None)
    if grid is None:
        if chain is None:
            raise DQVerifyError(f"{out}: regions.json is missing (a dynamic model's controller "
                                "needs it)")
        regions = tuple((np.asarray(r.lo), np.asarray(r.hi), float(r.mu)) for r in chain.regions)
        centres = np.concatenate([lat.centres() for lat in chain.lattices])
        points = centres[np.asarray(ctrl.domain, bool)]
        count = len(centres)
    else:
        domain = np.asarray(ctrl.domain)
        count = grid.size
    chosen = _chosen(ctrl) if grid is not None else None
    states = path = None
    tf = out / "trajectory.csv"
    if tf.exists():
        with open(tf, newline="") as fh:
            rows = list(csv.reader(fh))
        names = list(problem.system.state_names)
        head = rows[0]
        cols = [head.index(n) for n in names if n in head]
        if len(cols) == len(names) and len(rows) > 1:
            states = np.array([[float(r[c]) for c in cols] for r in rows[1:]])
    rf = out / "regions.json"
    if rf.exists():
        gp = json.loads(rf.read_text()).get("guide_path")
        path = None if gp is None else np.asarray(gp, float)
    return PlotData(problem, grid, domain, points, regions, states, path, count, chosen)


def parse_dims(text, names) -> tuple:
    """``"x,y"`` (state names or 0-based indices) as two coordinate indices."""
    parts = [t.strip() for t in str(text).split(",")]
    if len(parts) != 2:
        raise DQVerifyError(f"--plot-dims: expected two coordinates such as "
                            f"{names[0]},{names[min(1, len(names) - 1)]}, got {text!r}")
    out = []
    for t in parts:
        if t in names:
            out.append(list(names).index(t))
        elif t.isdigit() and int(t) < len(names):
            out.append(int(t))
        else:
            raise DQVerifyError(f"--plot-dims: {t!r} is no state coordinate (the states are "
                                f"{', '.join(names)})")
    if out[0] == out[1]:
        raise DQVerifyError(f"--plot-dims: two different coordinates are needed, got {text!r}")
    return tuple(out)


def _domain_image(grid, domain, a, b):
    """(edges along a, edges along b, fraction (nb, na)) of winning cells per (a, b) pixel."""
    coords = grid.coords(np.arange(grid.size))
    na, nb = int(grid.npts[a]), int(grid.npts[b])
    key = coords[:, a].astype(np.int64) * nb + coords[:, b]
    total = np.bincount(key, minlength=na * nb)
    won = np.bincount(key, weights=np.asarray(domain, float), minlength=na * nb)
    frac = np.where(total > 0, won / np.maximum(total, 1), 0.0).reshape(na, nb).T
    ea = grid.first[a] + (np.arange(na + 1) - 0.5) * grid.eta[a]
    eb = grid.first[b] + (np.arange(nb + 1) - 0.5) * grid.eta[b]
    return ea, eb, frac


def _shade_constrained(ax, s, p, dims, colour, res=240):
    """Shade the points of the plotted plane where the set ``s`` (boxes and ``where``) holds,
    the other coordinates at the middle of the set's first box clipped to the state space."""
    a, b = dims
    lo, hi = p.state_lower, p.state_upper
    box = s.boxes[0]
    mid = (np.maximum(np.asarray(box.lo, float), lo) + np.minimum(np.asarray(box.hi, float), hi)) / 2
    A, B = np.meshgrid(np.linspace(lo[a], hi[a], res), np.linspace(lo[b], hi[b], res))
    X = np.tile(mid, (A.size, 1))
    X[:, a], X[:, b] = A.ravel(), B.ravel()
    inside = s.contains(X).reshape(A.shape).astype(float)
    ax.contourf(A, B, inside, levels=[0.5, 1.5], colors=[colour], alpha=0.45)
    ax.contour(A, B, inside, levels=[0.5], colors=[colour], linewidths=0.8)


def render(data: PlotData, file=None, *, dims=(0, 1), fmt=None, show_input=None):
    """Draw ``data`` projected on the state coordinates ``dims``; save to ``file`` (PNG or SVG
    by its suffix, or ``fmt``). ``show_input``: the index of an input coordinate to colour the
    winning domain by (the input the controller applies first in each cell; 2-D uniform
    grids, where a cell is a pixel). Returns the matplotlib figure (closed: read its
    artists)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    p = data.problem
    names = list(p.system.state_names)
    a, b = dims
    n = len(names)
    fig, ax = plt.subplots(figsize=(8.6, 6.4))
    lo, hi = np.asarray(p.state_lower, float), np.asarray(p.state_upper, float)
    ax.set_xlim(lo[a], hi[a])
    ax.set_ylim(lo[b], hi[b])
    span = (hi[a] - lo[a]) / max(hi[b] - lo[b], 1e-300)
    if 0.2 < span < 5:
        ax.set_aspect("equal")
    ax.set_xlabel(names[a])
    ax.set_ylabel(names[b])
    handles = []
    # the winning domain first, under everything else
    if show_input is not None:
        if data.chosen is None or data.grid is None or data.grid.n != 2:
            raise DQVerifyError("--plot-input colours the winning domain of a uniform grid in "
                                "two state coordinates (a cell is then a pixel); this run has "
                                + ("a dynamic model" if data.grid is None else
                                   f"{n} state coordinates" if data.chosen is not None else
                                   "an automaton controller"))
        j = int(show_input)
        ea, eb, _ = _domain_image(data.grid, data.domain, a, b)
        coords = data.grid.coords(np.arange(data.grid.size))
        img = np.full((int(data.grid.npts[b]), int(data.grid.npts[a])), np.nan)
        img[coords[:, b], coords[:, a]] = data.chosen[:, j]
        mesh = ax.pcolormesh(ea, eb, np.ma.masked_invalid(img), cmap="coolwarm", alpha=0.7,
                             shading="flat", zorder=0.5)
        uname = p.system.input_names[j]
        fig.colorbar(mesh, ax=ax, shrink=0.7, pad=0.02, label=f"{uname} chosen (first step)")
        handles.append(Patch(facecolor="lightgray", label=f"winning domain, coloured by "
                                                          f"{uname}, "
                                                          f"{int(np.count_nonzero(data.domain)):,} cells"))
    elif data.domain is not None and data.grid is not None:
        ea, eb, frac = _domain_image(data.grid, data.domain, a, b)
        ax.pcolormesh(ea, eb, np.ma.masked_where(frac <= 0, frac), cmap="Blues", vmin=0,
                      vmax=1, alpha=0.55, shading="flat", zorder=0.5)
        label = ("winning domain" if n == 2 else
                 "winning domain (shade: share of the cells over the other coordinates)")
        handles.append(Patch(facecolor=plt.get_cmap("Blues")(0.8), alpha=0.55,
                             label=f"{label}, {int(np.count_nonzero(data.domain)):,} cells"))
    elif data.domain_points is not None:
        if len(data.domain_points):
            ax.scatter(data.domain_points[:, a], data.domain_points[:, b], s=2,
                       color="tab:blue", alpha=0.35, linewidths=0, zorder=0.5)
        handles.append(Line2D([], [], marker="o", linestyle="", color="tab:blue", alpha=0.5,
                              markersize=4, label=f"winning states, "
                                                  f"{len(data.domain_points):,}"))
    excluded = set(p.exclude)
    palette = ["tab:green", "tab:orange", "tab:purple", "tab:cyan", "tab:olive", "tab:pink",
               "tab:brown", "tab:gray"]
    k = 0
    for name, s in p.sets.items():
        is_ex = name in excluded
        colour = "black" if is_ex else palette[k % len(palette)]
        k += 0 if is_ex else 1
        if s.where:  # a set with constraints: shade where it holds on the plotted plane
            _shade_constrained(ax, s, p, dims, colour)
        for box in s.boxes:
            x0, x1 = max(box.lo[a], lo[a]), min(box.hi[a], hi[a])
            y0, y1 = max(box.lo[b], lo[b]), min(box.hi[b], hi[b])
            kw = (dict(facecolor=colour, alpha=0.8 if is_ex else 0.35, edgecolor=colour)
                  if not s.where else
                  dict(fill=False, edgecolor=colour, linestyle="--", linewidth=0.8))
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, zorder=1, **kw))
        handles.append(Patch(facecolor=colour, alpha=0.8 if is_ex else 0.35,
                             label=f"{name}{' (excluded)' if is_ex else ''}"))
    if data.regions:
        mus = np.array([r[2] for r in data.regions])
        spread = mus.max() - mus.min()
        pad = 0.1 * mus.min() if spread < 1e-9 * mus.max() else 0.0
        norm = Normalize(mus.min() - pad, mus.max() + pad)
        cmap = plt.get_cmap("viridis")
        for rlo, rhi, mu in data.regions:
            ax.add_patch(Rectangle((rlo[a], rlo[b]), rhi[a] - rlo[a], rhi[b] - rlo[b],
                                   fill=False, edgecolor=cmap(norm(mu)), linewidth=0.6, zorder=2))
        sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
        fig.colorbar(sm, ax=ax, shrink=0.7, label="μ of the region", pad=0.02)
    if data.path is not None and len(data.path) and data.path.shape[1] > max(a, b):
        ax.plot(data.path[:, a], data.path[:, b], color="tab:green", linewidth=1.2, zorder=3)
        handles.append(Line2D([], [], color="tab:green", linewidth=1.2, label="guide path"))
    if p.initial is not None:
        x0 = np.asarray(p.initial, float)
        ax.plot(x0[a], x0[b], "o", color="tab:red", markersize=7, zorder=5,
                markeredgecolor="white")
        handles.append(Line2D([], [], marker="o", linestyle="", color="tab:red",
                              markersize=7, label="start"))
    if data.states is not None and len(data.states):
        X = data.states
        ax.plot(X[:, a], X[:, b], color="tab:red", linewidth=0.9, zorder=4)
        ax.plot(X[-1, a], X[-1, b], "s", color="tab:red", markersize=5, zorder=5)
        handles.append(Line2D([], [], color="tab:red", linewidth=0.9,
                              label=f"closed loop (real dynamics), {len(X) - 1} steps"))
        handles.append(Line2D([], [], marker="s", linestyle="", color="tab:red", markersize=5,
                              label="end of the run"))
    rest = [names[i] for i in range(n) if i not in (a, b)]
    proj = (f"projection on ({names[a]}, {names[b]})"
            + (f"; over every {', '.join(rest)}" if rest else ""))
    title = f"{p.name}: {p.formula}\n{proj}"
    if data.regions:
        title += f"; {len(data.regions)} regions, {data.states_count:,} abstract states"
    ax.set_title(title, fontsize=9)
    bar = bool(data.regions) or show_input is not None  # a colour bar sits right of the axes
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.3 if bar else 1.02, 1.0),
              fontsize=8, frameon=False, borderaxespad=0)
    if file is not None:
        fmt = fmt or (Path(file).suffix.lstrip(".").lower() or "png")
        if fmt not in ("png", "svg"):
            raise DQVerifyError(f"{file}: a plot is written as PNG or SVG, not {fmt!r}")
        with atomic_path(file) as tmp:
            fig.savefig(tmp, dpi=130, bbox_inches="tight", format=fmt)
    plt.close(fig)
    return fig


def plot_solution(sol, traj=None, path=None, *, file=None, dims=(0, 1), fmt=None,
                  show_input=None):
    """Draw ``sol`` (a uniform or dynamic solution) and optionally a trajectory; save to
    ``file``."""
    return render(plot_data(sol, traj, path), file, dims=dims, fmt=fmt, show_input=show_input)
