"""Tiles on a dask.distributed cluster (``--scheduler``, ``[execution] scheduler``).

A uniform run is split into tiles (contiguous cell ranges, :mod:`dqverify.abstractions.tiles`);
each dask worker holds one :class:`TileWorker` actor that owns a contiguous block of tiles and
keeps, on that worker, everything per (cell, input) pair of its cells:

* the actor receives the spec's parsed TOML (plain tables, numbers and strings, validated
  again by the same parser as the command line: no code is shipped), compiles the spec's
  kernels in its own process, and builds the successor boxes of its tiles in its own memory
  (or memory-mapped files in ``--spill-dir`` on its machine); then it buckets them into its
  predecessor indexes;
* the fixed points run level by level (:class:`dqverify.games.fixpoints.ReachSweep`,
  :class:`~dqverify.games.fixpoints.SafetySweep`, the very code of the in-process run): the
  client sends each level's frontier (the nodes won or lost on the previous level, the only
  "halo" a tile needs) to every actor, each actor processes the pairs of its tiles and returns
  the nodes of its own cells that changed, and the client merges them into the next frontier.
  A pair belongs to its cell's tile, so every write of a level is local to one actor, and the
  result is the in-process one exactly (values, winning sets, permissive bits, controller
  bytes; tested);
* the nested games (recurrence, persistence, reach-and-stay, the response monitors) call the
  same two fixed points and :func:`~dqverify.games.fixpoints.pairs_inside` (one call per actor);
* the independent checks: the certificate check runs on the actors (each checks the pairs of
  its cells against the controller's per-cell arrays), the growth-bound sampling fetches the
  boxes of its 2,000 sampled pairs, and the closed-loop model check and the simulation read
  the boxes of the controller's chosen pairs only (one per cell and memory state, gathered
  once: :meth:`RemoteTiles.closed_loop_view`).

What the client holds is per *cell* (values, winning sets, labels, controller) plus the
per-pair tables the controller itself consists of (its permissive input sets); the successor
boxes, indexes and counters never leave the workers.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import os
import time

import numpy as np

from .abstractions.backend import Backend
from .abstractions.pipes import PipeCheck, PipeFilter
from .abstractions.succ import model_arrays
from .abstractions.tiles import Spill, TilePlan
from .abstractions.uniform import TransitionBoxes
from .checks.certify import _check
from .errors import DQVerifyError, UnsupportedFormula
from .games.fixpoints import (
    ReachSweep,
    SafetySweep,
    first_frontier,
    pairs_inside_ranges,
    predecessor_index,
)
from .games.fixpoints.kernels import _merge
from .games.formula import always_holds, between_samples_obligation
from .games.fixpoints.sweeps import _node_dtype
from .games.onthefly import LocalCells
from .io.report import peak_memory_mb
from .io.spec import parse_spec
from .symbolic import input_lattice, post_error_of, problem_kernels, uniform_abstraction

__all__ = ["Cluster", "RemoteBoxes", "RemoteCells", "RemoteTiles", "TileWorker",
           "solve_remote", "distribute_boxes"]

log = logging.getLogger("dqverify.distributed")

def _import_distributed():
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise DQVerifyError("--scheduler needs dask.distributed: pip install \"dqverify[dask]\"") \
            from None
    return distributed


class Cluster:
    """A dask client: on a :class:`distributed.LocalCluster` of N worker processes (one thread
    each; numba's threads work inside), or connected to a running scheduler."""

    def __init__(self, scheduler, timeout=60, client=None):
        if client is not None:  # an existing client (tests, notebooks): not closed here
            self._cluster, self.client, self._own = None, client, False
            self.threads = None
            self.handles = []
            self.name = str(client.scheduler.address)
            self.workers = sorted(client.nthreads())
            return
        self._own = True
        self.threads = None  # numba threads per worker (None: the worker's default)
        kind, arg = scheduler
        dist = _import_distributed()
        # dask's own progress (INFO) would drown ours on stderr
        logging.getLogger("distributed").setLevel(logging.WARNING)
        self._cluster = None
        t0 = time.perf_counter()
        if kind == "local":
            try:
                self._cluster = dist.LocalCluster(n_workers=arg, threads_per_worker=1,
                                                  processes=True, dashboard_address=None,
                                                  silence_logs=logging.ERROR)
            except Exception as e:  # e.g. a script without the __main__ guard (spawn)
                raise DQVerifyError(f"cannot start a local dask cluster of {arg} workers: "
                                    f"{type(e).__name__}: {e} (a Python script that starts one "
                                    f"needs the `if __name__ == \"__main__\":` guard)") from None
            try:
                self.client = dist.Client(self._cluster, direct_to_workers=True)
            except Exception:
                self._cluster.close()
                raise
            self.name = f"local:{arg}"
            self.threads = max(1, (os.cpu_count() or 1) // arg)
        else:
            try:
                # actor calls go straight to the workers, not through the scheduler
                self.client = dist.Client(arg, timeout=timeout, direct_to_workers=True)
            except (OSError, TimeoutError) as e:
                raise DQVerifyError(f"cannot reach the dask scheduler at {arg}: {e}") from None
            self.name = arg
        try:
            workers = sorted(self.client.nthreads())  # (scheduler_info() lists at most 5)
            if not workers:
                self.client.wait_for_workers(1, timeout=timeout)
                workers = sorted(self.client.nthreads())
        except Exception as e:
            self.close()
            raise DQVerifyError(f"no dask worker joined the scheduler at {self.name} within "
                                f"{timeout} s ({type(e).__name__})") from None
        self.workers = workers
        self.handles = []  # RemoteTiles to close before the client
        log.info("dask: %d workers on %s (%.1f s)", len(workers), self.name,
                 time.perf_counter() - t0)

    def close(self):
        for h in getattr(self, "handles", ()):
            h.close()
        self.handles = []
        if not self._own:
            return
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def assign(ranges, workers: int) -> list:
    """Contiguous blocks of tiles, one per worker (at most ``workers``, none empty), as close
    to equal in cells as the tiles allow."""
    N = ranges[-1][1]
    blocks, cur, k = [], [], 0
    for r in ranges:
        cur.append(r)
        k_left = workers - len(blocks)
        if k_left > 1 and r[1] >= N * (len(blocks) + 1) / workers:
            blocks.append(cur)
            cur = []
    if cur:
        blocks.append(cur)
    return blocks


def fingerprint(problem, grid, inputs) -> tuple:
    """What the workers' abstraction depends on, to check that a worker rebuilt the client's
    problem: grid, inputs, sampling, growth bound, labels' sets and semantics' parameters."""
    import hashlib
    h = hashlib.sha256()
    for a in (grid.npts, grid.first, grid.eta, np.asarray(grid.periodic_mask), inputs,
              np.array([problem.tau, problem.substeps], np.float64)):
        h.update(np.ascontiguousarray(a).tobytes())
    dist = problem.disturbance
    h.update(repr((problem.growth_kind, tuple(problem.growth_depends_on_state or ()),
                   str(problem.growth_fn), str(problem.system.f), problem.system.discrete,
                   problem.exclude,
                   None if problem.measurement_error is None
                   else problem.measurement_error.tolist(),
                   None if dist is None else [d.tolist() for d in dist],
                   None if problem.conditions is None else problem.conditions.epsilon)).encode())
    return h.hexdigest()


class TileWorker:
    """The actor of one dask worker: the tiles ``ranges`` (a contiguous block of cells) of the
    spec ``data`` (its parsed TOML: plain tables, numbers and strings, validated again here),
    their successor boxes, indexes and the state of the current fixed point."""

    def __init__(self, data, file, ranges, semantics, auto_table, spill_dir=None, boxes=None,
                 threads=None, expect=None, excluded=None, pipes=None):
        self.threads = threads
        #: the flow pipes of between_samples = "proven": None (off) or {"half": the
        #: half-widths they start from, None for the cells'}
        self.pipes = pipes
        self.pipe_check = None
        self.data, self.file, self.ranges = data, file, [tuple(r) for r in ranges]
        self.semantics, self.auto_table, self.spill_dir = semantics, auto_table, spill_dir
        self.c0, self.c1 = self.ranges[0][0], self.ranges[-1][1]
        self.given = boxes  # an abstraction built elsewhere (distribute_boxes), else None
        self.busy = 0.0
        self.expect = expect  # the client's fingerprint of the problem
        self.excluded = excluded  # the client's cells without transitions (its labels)
        self.boxes = self.index = self.sweep = None
        self.cells = self.new = self.choice = None

    def _set_threads(self):
        """Workers sharing a machine split numba's threads between them. numba's setting is
        per calling thread, and dask runs actor methods on its own thread: so each method
        sets it."""
        if self.threads:
            import numba
            numba.set_num_threads(max(1, min(int(self.threads),
                                             numba.config.NUMBA_NUM_THREADS)))

    # ------------------------------------------------------------------ abstraction
    def build(self) -> dict:
        """Parse the spec, compile its kernels here, build and index the boxes of the tiles."""
        self._set_threads()
        t0 = t1 = time.perf_counter()
        if self.given is not None:
            self.boxes = dataclasses.replace(self.given, backend=None,
                                             tiles=TilePlan(self.ranges, None, 0, "given"))
            self.given = None
        else:
            t1 = self._build_from_spec()
        t2 = time.perf_counter()
        self.index = predecessor_index(self.boxes)
        M = self.boxes.n_inputs
        enabled = int(np.count_nonzero(self.boxes.lo[self.c0 * M:self.c1 * M, 0] >= 0))
        return {"pipes": self.pipe_check,
                "transitions": int(self.boxes.n_transitions),
                "nonfinite_pairs": int(self.boxes.nonfinite_pairs), "enabled_pairs": enabled,
                "kernels_s": t1 - t0, "abstraction_s": t2 - t1,
                "index_s": time.perf_counter() - t2}

    def _build_from_spec(self) -> float:
        """The boxes of this worker's tiles from the spec; returns when the kernels were
        ready (the abstraction's start)."""
        p = parse_spec(self.data, self.file)
        grid = p.state_grid()
        inputs = input_lattice(p)
        if self.expect is not None and fingerprint(p, grid, inputs) != self.expect:
            raise DQVerifyError("the problem rebuilt on a dask worker from the spec differs "
                                "from the client's (was the Problem changed after it was "
                                "parsed? a distributed run needs it as the spec says)")
        kern = problem_kernels(p, {})
        t1 = time.perf_counter()
        # in this worker's memory; spilled to disk only into a folder the user names
        plan = TilePlan(self.ranges, Spill(self.spill_dir) if self.spill_dir else None, 0,
                        "dask worker")
        post, filt = "auto", None
        if self.pipes is not None:  # the same post bound and pipes as the client would use
            post = (post_error_of(p, grid.first, grid.last, inputs)
                    if self.semantics == "refinement" and not p.system.discrete else None)
            preds, _ = between_samples_obligation(p.task, p.formula)
            holds = always_holds(preds, p.sets, p.periodic, p.state_lower, p.state_upper)
            half = self.pipes["half"]
            filt = PipeFilter(p, grid, kern, inputs, holds, post,
                              None if half is None else np.asarray(half, float))
        self.boxes, _, _ = uniform_abstraction(p, grid, inputs, kern, self.semantics,
                                               tiles=plan, auto_table=self.auto_table,
                                               excluded=self.excluded, post_error=post,
                                               pipes=filt)
        self.pipe_check = None if filt is None else filt.check().to_dict()
        self.excluded = None
        return t1

    def rows(self, pairs):
        """The boxes (lo, hi) of pairs of this worker's cells."""
        pairs = np.asarray(pairs, np.int64)
        return np.asarray(self.boxes.lo[pairs]), np.asarray(self.boxes.hi[pairs])

    def _slice(self, a):
        """This worker's pairs of a (Q, N*M) array."""
        M = self.boxes.n_inputs
        return np.ascontiguousarray(a[:, self.c0 * M:self.c1 * M])

    def _full(self, part, Q):
        """A (Q, N*M) array, zero outside this worker's pairs (untouched pages cost nothing)."""
        M, N = self.boxes.n_inputs, self.boxes.n_cells
        a = np.zeros((Q, N * M), np.bool_)
        a[:, self.c0 * M:self.c1 * M] = part
        return a

    def _own(self, nodes, N):
        c = nodes % N
        return nodes[(c >= self.c0) & (c < self.c1)]

    # ------------------------------------------------------------------ fixed points
    def reach_start(self, target, domain, pair_ok, mon) -> None:
        self._set_threads()
        Q = mon.Q
        ok = None if pair_ok is None else self._full(pair_ok, Q)
        self.sweep = ReachSweep(self.boxes, self.index.parts, mon, target, domain, ok)

    def reach_level(self, frontier, level):
        self._set_threads()
        t0 = time.perf_counter()
        sw = self.sweep
        sw.level(frontier, len(frontier), level)
        out = np.concatenate([sw.found[t, :sw.nfound[t]] for t in range(len(sw.nfound))])
        self.busy += time.perf_counter() - t0
        return out

    def peak_mb(self) -> float:
        """Peak resident memory of this worker's process (MB)."""
        return peak_memory_mb()

    def busy_seconds(self) -> float:
        """Seconds spent in the fixed-point levels (the rest of a level is communication)."""
        return self.busy

    def reach_finish(self):
        allowed = self._slice(self.sweep.allowed)
        self.sweep = None
        return allowed

    def safety_start(self, safe, sure, mon):
        self._set_threads()
        sw = self.sweep = SafetySweep(self.boxes, self.index.parts, mon, safe, sure)
        buf = np.empty(sw.found.shape[1], sw.found.dtype)
        nf = sw.start(buf)
        return self._own(buf[:nf], self.boxes.n_cells)

    def safety_level(self, frontier):
        self._set_threads()
        t0 = time.perf_counter()
        sw = self.sweep
        sw.level(frontier, len(frontier))
        buf = np.empty(sw.found.shape[1], sw.found.dtype)
        out = buf[:sw.merge(buf)].copy()
        self.busy += time.perf_counter() - t0
        return out

    def safety_finish(self):
        self._set_threads()
        sw = self.sweep
        sw.gct = sw.found = None
        good = np.zeros((sw.alive.shape[0], self.boxes.n_cells * self.boxes.n_inputs), np.bool_)
        sw.good(good)
        self.sweep = None
        return self._slice(good)

    def pairs_inside(self, Z, mon):
        self._set_threads()
        good = np.zeros((mon.Q, self.boxes.n_cells * self.boxes.n_inputs), np.bool_)
        pairs_inside_ranges(self.boxes, Z, mon, self.ranges, good)
        return self._slice(good)

    # ------------------------------------------------------------------ checks
    def certify(self, args):
        self._set_threads()
        K, N = args[0].shape
        bad = np.zeros((K, N), np.bool_)
        for a, b in self.ranges:
            _check(model_arrays(self.boxes), self.boxes.n_inputs, args, a, b, bad)
        return np.argwhere(bad)

    def chosen_rows(self, choice):
        """(K, cells, n) lo and hi of the pairs (i, choice[m, i]) of this worker's cells i (-1
        rows where there is no choice)."""
        M = self.boxes.n_inputs
        ch = np.asarray(choice[:, self.c0:self.c1], np.int64)
        cells = np.arange(self.c0, self.c1, dtype=np.int64)
        pairs = np.where(ch >= 0, cells[None, :] * M + ch, 0)
        lo = np.asarray(self.boxes.lo[pairs.ravel()]).reshape(ch.shape + (-1,))
        hi = np.asarray(self.boxes.hi[pairs.ravel()]).reshape(ch.shape + (-1,))
        lo[ch < 0] = -1
        hi[ch < 0] = -1
        return lo, hi

    # ------------------------------------------------------------------ sweeps
    # The sweeps of games.onthefly (automaton formulas): this worker runs their kernels over
    # its own cells against its copy of the client's (automaton state, cell) masks, returns
    # what changed on its cells, and is told what changed elsewhere (RemoteCells).
    def _codes(self, mask):
        """Flat node ids q·N + c of the True entries of ``mask`` on this worker's cells."""
        q, c = np.nonzero(mask[:, self.c0:self.c1])
        return q.astype(np.int64) * self.boxes.n_cells + self.c0 + c

    def sweep_open(self, letters):
        self.cells = LocalCells(self.boxes, letters, self.ranges)

    def sweep_offset_range(self, per):
        self._set_threads()
        omin, omax, live = self.cells.offset_range(np.asarray(per, bool))
        return omin, omax, live[self.c0:self.c1]

    def sweep_safety_begin(self, active, sure, alive):
        self.cells.safety_begin(active, sure, np.array(alive, np.bool_))

    def sweep_safety_sweep(self):
        self._set_threads()
        t0 = time.perf_counter()
        before = self.cells.alive[:, self.c0:self.c1].copy()
        self.cells.safety_sweep()
        lost = before & ~self.cells.alive[:, self.c0:self.c1]
        q, c = np.nonzero(lost)
        self.busy += time.perf_counter() - t0
        return q.astype(np.int64) * self.boxes.n_cells + self.c0 + c

    def sweep_safety_kill(self, codes):
        self.cells.alive.ravel()[codes] = False
        self.cells.nxt.ravel()[codes] = False

    def sweep_safety_choose(self):
        self._set_threads()
        choice = np.full(self.cells.alive.shape, -1, np.int32)
        self.cells.safety_choose(choice)
        return choice[:, self.c0:self.c1]

    def sweep_attract_begin(self, player, G, D, A):
        self.cells.attract_begin(player, G, D, np.array(A, np.bool_))
        self.new = np.zeros(A.shape, np.bool_)
        self.choice = np.full(A.shape, -1, np.int32)

    def sweep_attract_level(self, cand):
        self._set_threads()
        t0 = time.perf_counter()
        self.cells.attract_level(cand, self.choice, self.new)
        codes = self._codes(self.new)
        ch = self.choice.ravel()[codes]
        self.new[:, self.c0:self.c1] = False
        self.busy += time.perf_counter() - t0
        return codes, ch

    def sweep_attract_add(self, codes):
        self.cells.A.ravel()[codes] = True

    def sweep_stay_choice(self, D, nodes):
        self._set_threads()
        choice = np.full(D.shape, -1, np.int32)
        self.cells.stay_choice(D, nodes, choice)
        codes = self._codes(choice >= 0)
        return codes, choice.ravel()[codes]

    def sweep_finish(self):
        if getattr(self, "cells", None) is not None:
            self.cells.finish()
        self.cells = self.new = self.choice = None

    def close(self):
        plan = None if self.boxes is None else self.boxes.tiles
        if plan is not None and plan.spill is not None:
            plan.spill.close()
        self.boxes = self.index = self.sweep = None


class RemoteRows:
    """``boxes.lo`` / ``boxes.hi`` of a remote abstraction: rows fetched from the actors that
    own them (an int, an int array, or (rows, column)); after the closed-loop view is built,
    the chosen pairs' rows are read from it without a round trip."""

    def __init__(self, tiles, which):
        self.tiles, self.which = tiles, which

    def __getitem__(self, key):
        col = None
        if isinstance(key, tuple):
            key, col = key
        scalar = np.ndim(key) == 0
        if isinstance(key, slice):
            raise DQVerifyError("the whole abstraction is not gathered from the dask workers "
                                "(this command needs it in process: run it without "
                                "--scheduler)")
        rows = self.tiles.rows(np.atleast_1d(np.asarray(key, np.int64)))[self.which]
        if col is not None:
            rows = rows[:, col]
        return rows[0] if scalar else rows


class RemoteTiles:
    """The client's handle on the actors of a distributed abstraction (``boxes.remote``)."""

    def __init__(self, cluster, actors, blocks, N, M):
        self.cluster, self.actors, self.blocks, self.N, self.M = cluster, actors, blocks, N, M
        self.starts = np.array([b[0][0] for b in blocks], np.int64)
        self.view = None  # (choice, lo, hi) of the chosen pairs once gathered
        self.levels = 0
        self.calls = 0

    def _all(self, method, *args):
        return self._each(method, lambda k: args)

    def _each(self, method, args_of):
        try:
            futs = [getattr(a, method)(*args_of(k)) for k, a in enumerate(self.actors)]
            self.calls += len(futs)
            return [f.result() for f in futs]
        except (OSError, TimeoutError) as e:  # dask's comm errors: a worker is gone
            raise DQVerifyError(f"a dask worker of {self.cluster.name} failed during "
                                f"{method} ({type(e).__name__}: {e})") from None

    def _pair_slice(self, a, k):
        b = self.blocks[k]
        return np.ascontiguousarray(a[:, b[0][0] * self.M:b[-1][1] * self.M])

    def _assemble(self, parts, Q):
        out = np.zeros((Q, self.N * self.M), np.bool_)
        for b, part in zip(self.blocks, parts):
            out[:, b[0][0] * self.M:b[-1][1] * self.M] = part
        return out

    def rows(self, pairs):
        pairs = np.asarray(pairs, np.int64)
        if self.view is not None:
            got = self._from_view(pairs)
            if got is not None:
                return got
        owner = np.searchsorted(self.starts, pairs // self.M, side="right") - 1
        if not self.actors:
            raise DQVerifyError("the boxes of this distributed run stayed on its dask workers, "
                                "which are gone: only the controller's chosen pairs were kept")
        lo = hi = None
        futs = []
        for k in np.unique(owner):
            sel = np.flatnonzero(owner == k)
            futs.append((sel, self.actors[k].rows(pairs[sel])))
        for sel, f in futs:
            a, b = f.result()
            if lo is None:
                lo = np.empty((len(pairs), a.shape[1]), a.dtype)
                hi = np.empty_like(lo)
            lo[sel], hi[sel] = a, b
        self.calls += len(futs)
        return lo, hi

    def _from_view(self, pairs):
        choice, vlo, vhi = self.view
        K = choice.shape[0]
        cells, js = pairs // self.M, pairs % self.M
        hit = choice[:, cells] == js[None, :]
        if not hit.any(axis=0).all():
            return None
        m = np.argmax(hit, axis=0)
        r = cells * K + m
        return vlo[r], vhi[r]

    # -------------------------------------------------------------- fixed points
    def reach(self, target, domain, pair_ok, mon):
        Q, N = target.shape
        ok = None if pair_ok is None else np.broadcast_to(np.asarray(pair_ok, bool),
                                                          (Q, N * self.M))
        self._each("reach_start", lambda k: (target, domain,
                                             None if ok is None else self._pair_slice(ok, k),
                                             mon))
        ndt = _node_dtype(Q * N)
        value = np.full((Q, N), -1, np.int32)
        value[target] = 0
        queued = target.copy()
        frontier = np.zeros(Q * N, ndt)
        nf = first_frontier(target, frontier)
        level = 0
        while nf > 0:
            found = np.concatenate(self._all("reach_level", frontier[:nf].copy(), level)
                                   ).astype(ndt)
            nf = _merge(found[None, :], np.array([len(found)], np.int64), queued, frontier)
            value.ravel()[frontier[:nf]] = level + 1
            level += 1
        self.levels += level
        allowed = self._assemble(self._all("reach_finish"), Q)
        return value, allowed

    def safety(self, safe, sure, mon):
        Q, N = safe.shape
        ndt = _node_dtype(Q * N)
        dead = np.sort(np.concatenate(self._all("safety_start", safe, sure, mon)).astype(ndt))
        alive = np.ones((Q, N), np.bool_)
        alive.ravel()[dead] = False
        frontier = dead
        while len(frontier):
            frontier = np.sort(np.concatenate(self._all("safety_level", frontier)).astype(ndt))
            alive.ravel()[frontier] = False
            self.levels += 1
        good = self._assemble(self._all("safety_finish"), Q)
        return alive, good

    def pairs_inside(self, Z, mon):
        return self._assemble(self._all("pairs_inside", Z, mon), Z.shape[0])

    # -------------------------------------------------------------- checks
    def certify(self, args):
        K, N = args[0].shape
        bad = np.zeros((K, N), np.bool_)
        for rows in self._all("certify", args):
            if len(rows):
                bad[rows[:, 0], rows[:, 1]] = True
        return bad

    def closed_loop_view(self, controller, grid, excluded):
        """(controller', boxes') for the closed-loop model check: boxes' holds, for each cell
        i and memory m, the box of the chosen pair (i, choice[m, i]) as row i*K + m, and
        controller' chooses "input" m in memory m; the closed loop of (controller', boxes')
        is that of (controller, boxes) (its inputs are renamed only)."""
        choice = np.ascontiguousarray(controller.choice, np.int32)
        K, N = choice.shape
        parts = self._all("chosen_rows", choice)
        n = parts[0][0].shape[2]
        lo = np.empty((N * K, n), parts[0][0].dtype)
        hi = np.empty_like(lo)
        lo3, hi3 = lo.reshape(N, K, n), hi.reshape(N, K, n)
        for b, (a, c) in zip(self.blocks, parts):
            s, e = b[0][0], b[-1][1]
            lo3[s:e] = a.transpose(1, 0, 2)
            hi3[s:e] = c.transpose(1, 0, 2)
        self.view = (choice, lo, hi)
        ctrl = copy.copy(controller)
        # "input" m of memory m (renamed back in counterexamples: pipeline._real_inputs)
        ctrl.inputs = np.zeros((K, np.atleast_2d(controller.inputs).shape[1]))
        ctrl.choice = np.where(choice >= 0, np.arange(K, dtype=np.int32)[:, None],
                               np.int32(-1)).astype(np.int32)
        boxes = TransitionBoxes(grid, np.zeros((K, 1)), lo, hi, excluded)
        return ctrl, boxes

    def close(self):
        if self.actors:
            try:
                self._all("close")
            except Exception:  # the workers may be gone already
                pass
        self.actors = []


class RemoteCells:
    """The sweeps' calls of :class:`~dqverify.games.onthefly.LocalCells`, answered by the
    dask workers that hold the boxes: each runs the kernels over its own cells and returns
    what changed there; the client merges and tells the others. Per level: the candidate
    cells (one byte per cell) out, the nodes that changed (ids) back and out again. The
    masks of a sub-game go out once per attractor."""

    def __init__(self, tiles: "RemoteTiles", model, letters):
        self.tiles, self.N = tiles, model.n_cells
        self.codes = np.zeros(0, np.int64)
        tiles._all("sweep_open", letters)

    def _spans(self):
        return [(b[0][0], b[-1][1]) for b in self.tiles.blocks]

    def _scatter(self, parts, choice=None, new=None) -> int:
        codes = np.concatenate([p[0] for p in parts]).astype(np.int64)
        if new is not None:
            new.ravel()[codes] = True
        if choice is not None:
            choice.ravel()[codes] = np.concatenate([p[1] for p in parts])
        self.codes = codes
        return len(codes)

    def offset_range(self, per) -> tuple:
        parts = self.tiles._all("sweep_offset_range", per)
        omin = np.min([p[0] for p in parts], axis=0)
        omax = np.max([p[1] for p in parts], axis=0)
        live = np.zeros(self.N, bool)
        for (s, e), p in zip(self._spans(), parts):
            live[s:e] = p[2]
        return omin, omax, live

    def safety_begin(self, active, sure, alive) -> None:
        self.alive = alive
        self.tiles._all("sweep_safety_begin", active, sure, alive)

    def safety_sweep(self) -> int:
        codes = np.concatenate(self.tiles._all("sweep_safety_sweep")).astype(np.int64)
        self.alive.ravel()[codes] = False
        self.tiles._all("sweep_safety_kill", codes)
        self.tiles.levels += 1
        return len(codes)

    def safety_choose(self, choice) -> None:
        for (s, e), part in zip(self._spans(), self.tiles._all("sweep_safety_choose")):
            choice[:, s:e] = part

    def attract_begin(self, player, G, D, A) -> None:
        self.A = A
        self.tiles._all("sweep_attract_begin", player, G, D, A)

    def attract_level(self, cand, choice, new) -> int:
        self.tiles.levels += 1
        return self._scatter(self.tiles._all("sweep_attract_level", cand), choice, new)

    def attract_add(self, new) -> None:
        self.A |= new
        self.tiles._all("sweep_attract_add", self.codes)

    def stay_choice(self, D, nodes, choice) -> None:
        self._scatter(self.tiles._all("sweep_stay_choice", D, nodes), choice)

    def finish(self) -> None:
        self.tiles._all("sweep_finish")


class DaskBackend(Backend):
    """The back-end of a distributed abstraction (:mod:`dqverify.abstractions.backend`): the
    fixed points, the certificate and the closed-loop view run on the workers through the
    :class:`RemoteTiles` handle; there is no index in process (each worker indexes its tiles)."""

    name = "dask"

    def __init__(self, tiles: "RemoteTiles"):
        self.tiles = tiles

    def index(self, local, boxes):
        return None  # each dask worker indexes its own tiles

    def reach(self, local, boxes, index, mon, target, domain, pair_ok):
        return self.tiles.reach(target, domain, pair_ok, mon)

    def safety(self, local, boxes, index, mon, safe, sure):
        return self.tiles.safety(safe, sure, mon)

    def pairs_inside(self, local, boxes, mon, Z):
        return self.tiles.pairs_inside(Z, mon)

    def reach_allowed(self, local, boxes, value, pair_ok):
        raise UnsupportedFormula("reach_allowed: the permissive table of a distributed run is "
                                 "the one its reach returned (result.allowed)")

    def certify(self, local, boxes, args):
        return self.tiles.certify(args)

    def sweep_cells(self, local, model, letters):
        return RemoteCells(self.tiles, model, letters)

    def closed_loop_view(self, controller, model):
        return self.tiles.closed_loop_view(controller, model.grid, model.excluded)


@dataclasses.dataclass
class RemoteBoxes(TransitionBoxes):
    """A uniform abstraction whose successor boxes stay on dask workers: ``lo``/``hi`` are
    :class:`RemoteRows`, ``backend`` a :class:`DaskBackend` over the :class:`RemoteTiles`
    handle."""

    enabled_pairs: int = 0
    #: the workers' flow pipes, joined (None where they did not run)
    pipes: object = None

    @property
    def remote(self) -> "RemoteTiles":
        return self.backend.tiles

    def enabled(self):
        raise DQVerifyError("the enabled pairs of a distributed abstraction stay on the dask "
                            "workers (this needs the abstraction in process: run without "
                            "--scheduler)")

    def enabled_count(self) -> int:
        return self.enabled_pairs


def _deal(cluster, ranges, args_of, grid, inputs):
    """One :class:`TileWorker` per worker on the contiguous blocks of ``ranges``
    (``args_of(block)``: its constructor arguments), built: the :class:`RemoteTiles` handle
    (registered with the cluster, which closes it) and the actors' build statistics."""
    blocks = assign(list(ranges), len(cluster.workers))
    futs = [cluster.client.submit(TileWorker, *args_of(b), actor=True, workers=[w], pure=False)
            for b, w in zip(blocks, cluster.workers)]
    actors = [f.result() for f in futs]
    tiles = RemoteTiles(cluster, actors, blocks, grid.size, len(inputs))
    cluster.handles.append(tiles)
    return tiles, tiles._all("build")


def _remote_boxes(grid, inputs, tiles, excluded, transitions, nonfinite, stats) -> RemoteBoxes:
    return RemoteBoxes(grid, inputs, RemoteRows(tiles, 0), RemoteRows(tiles, 1), excluded,
                       transitions, nonfinite_pairs=nonfinite, backend=DaskBackend(tiles),
                       enabled_pairs=sum(s["enabled_pairs"] for s in stats),
                       pipes=_joined_pipes([s.get("pipes") for s in stats]))


def _joined_pipes(checks):
    """The workers' :class:`PipeCheck` records as one (None when the pipes did not run): the
    pairs summed, the looseness the largest, the time the slowest worker's."""
    checks = [c for c in checks if c is not None]
    if not checks:
        return None
    return PipeCheck(checks[0]["pieces"], sum(c["pairs"] for c in checks),
                     sum(c["disabled"] for c in checks), sum(c["unsettled"] for c in checks),
                     max(c["looseness_cells"] for c in checks),
                     max(c["seconds"] for c in checks))


def solve_remote(problem, grid, inputs, semantics, plan, cluster, auto_table, excluded,
                 pipes=False):
    """Build the tiles of ``plan`` on the workers of ``cluster``: a :class:`RemoteBoxes`
    (``excluded``: the cells given no transitions, per cell, computed by the client).
    ``pipes``: False, or the half-widths the flow pipes start from (None: the cells'), each
    worker then disabling the pairs of its tiles whose pipe may leave what must hold
    (:class:`~dqverify.abstractions.pipes.PipeFilter`, whose canonical centres make the
    result independent of the split)."""
    expect = fingerprint(problem, grid, inputs)
    t0 = time.perf_counter()
    spec = None if pipes is False else {"half": None if pipes is None else
                                        np.asarray(pipes, float).tolist()}
    tiles, stats = _deal(cluster, plan.ranges, lambda b: (
        problem.raw, problem.file, b, semantics, auto_table, problem.spill_dir, None,
        cluster.threads, expect, excluded, spec), grid, inputs)
    log.info("dask: %d actors built %d tiles in %.2f s (kernels %.2f s, boxes %.2f s, index "
             "%.2f s, slowest worker)", len(tiles.actors), plan.n_tiles,
             time.perf_counter() - t0, max(s["kernels_s"] for s in stats),
             max(s["abstraction_s"] for s in stats), max(s["index_s"] for s in stats))
    return _remote_boxes(grid, inputs, tiles, excluded, sum(s["transitions"] for s in stats),
                         sum(s["nonfinite_pairs"] for s in stats), stats)


def distribute_boxes(boxes, cluster, ranges) -> RemoteBoxes:
    """An abstraction built in this process, dealt to the workers of ``cluster`` by the cell
    ranges ``ranges`` (each actor keeps its tiles' rows and indexes them): the fixed points
    and checks on the result run as in a distributed spec run. Every worker receives the whole
    arrays once, so this is for tests and small models; spec runs build the tiles on the
    workers (:func:`solve_remote`)."""
    tiles, stats = _deal(cluster, ranges, lambda b: (
        None, None, b, None, None, None, boxes, cluster.threads), boxes.grid, boxes.inputs)
    return _remote_boxes(boxes.grid, boxes.inputs, tiles, boxes.excluded, boxes.n_transitions,
                         boxes.nonfinite_pairs, stats)
