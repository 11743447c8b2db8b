"""Pictures like the paper's Fig. 2: obstacles, targets, regions coloured by μ, the guide
path and the closed-loop trajectory, projected on the first two state coordinates.

:func:`plot_solution` is the library call; ``dqverify verify SPEC --plot`` writes
``DIR/plot.png``. matplotlib is imported only here.
"""

from __future__ import annotations

import numpy as np

from .files import atomic_path

__all__ = ["plot_solution"]


def _shade_constrained(ax, s, p, dims, excluded, res=240):
    """Shade the points of the plotted plane where the set ``s`` (boxes and ``where``) holds,
    the other coordinates at the middle of the set's first box clipped to the state space."""
    a, b = dims
    lo, hi = p.state_lower, p.state_upper
    box = s.boxes[0]
    mid = (np.maximum(np.asarray(box.lo, float), lo) + np.minimum(np.asarray(box.hi, float), hi)) / 2
    xa = np.linspace(lo[a], hi[a], res)
    xb = np.linspace(lo[b], hi[b], res)
    A, B = np.meshgrid(xa, xb)
    X = np.tile(mid, (A.size, 1))
    X[:, a], X[:, b] = A.ravel(), B.ravel()
    inside = s.contains(X).reshape(A.shape).astype(float)
    colour = "black" if excluded else "tab:green"
    ax.contourf(A, B, inside, levels=[0.5, 1.5], colors=[colour], alpha=0.85 if excluded else 0.35)
    ax.contour(A, B, inside, levels=[0.5], colors=[colour], linewidths=0.8)


def plot_solution(sol, traj=None, path=None, *, file=None, dims=(0, 1)):
    """Draw ``sol`` (a uniform or dynamic solution) and optionally a trajectory; save to ``file``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    p = sol.problem
    a, b = dims
    fig, ax = plt.subplots(figsize=(7, 7))
    lo, hi = p.state_lower, p.state_upper
    ax.set_xlim(lo[a], hi[a])
    ax.set_ylim(lo[b], hi[b])
    ax.set_aspect("equal")
    excluded = set(p.exclude)
    for name, s in p.sets.items():
        if s.where:  # a set with constraints: shade where it holds on the plotted plane
            _shade_constrained(ax, s, p, dims, name in excluded)
        for box in s.boxes:
            x0, x1 = max(box.lo[a], lo[a]), min(box.hi[a], hi[a])
            y0, y1 = max(box.lo[b], lo[b]), min(box.hi[b], hi[b])
            kw = dict(facecolor="black", alpha=0.85) if name in excluded else \
                dict(facecolor="tab:green", alpha=0.35, edgecolor="tab:green")
            if s.where:  # the box only outlines it; the shading is the set
                kw = dict(fill=False, edgecolor="black" if name in excluded else "tab:green",
                          linestyle="--", linewidth=0.8)
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, **kw))
        if name not in excluded:
            bx = s.boxes[0]
            ax.annotate(name, ((max(bx.lo[a], lo[a]) + min(bx.hi[a], hi[a])) / 2,
                               (max(bx.lo[b], lo[b]) + min(bx.hi[b], hi[b])) / 2),
                        ha="center", va="center", fontsize=9)
    dm = sol.dynamic_model
    if dm is not None:
        mus = np.array([r.mu for r in dm.regions])
        spread = mus.max() - mus.min()
        pad = 0.1 * mus.min() if spread < 1e-9 * mus.max() else 0.0
        norm = Normalize(mus.min() - pad, mus.max() + pad)
        cmap = plt.get_cmap("viridis")
        for r in dm.regions:
            ax.add_patch(Rectangle((r.lo[a], r.lo[b]), r.hi[a] - r.lo[a], r.hi[b] - r.lo[b],
                                   fill=False, edgecolor=cmap(norm(r.mu)), linewidth=0.6))
        sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
        fig.colorbar(sm, ax=ax, shrink=0.7, label="μ of the region")
    path = sol.guide_path if path is None else path
    if path is not None:
        ax.plot(path[:, 0], path[:, 1], color="tab:green", linewidth=1.2, label="guide path")
    if traj is not None and len(traj.states):
        ax.plot(traj.states[:, a], traj.states[:, b], color="tab:red", linewidth=0.9,
                label="closed loop (real dynamics)")
        ax.plot(traj.states[0, a], traj.states[0, b], "o", color="tab:red")
    title = f"{p.name}: {p.formula}"
    if dm is not None:
        title += f"\n{len(dm.regions)} regions, {dm.n_states} abstract states"
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=8)
    if file is not None:
        with atomic_path(file) as tmp:
            fig.savefig(tmp, dpi=130, bbox_inches="tight", format="png")
    plt.close(fig)
    return fig
