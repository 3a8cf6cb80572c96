"""Persistent QP solvers behind one small interface, chosen by a solver profile.

Every backend solves the same dense problem with a fixed structure::

    minimise ½ xᵀ H x + gᵀ x   subject to   l ≤ C x ≤ u,   lb ≤ x ≤ ub

It is set up once with the structure and updated in place each cycle
(``update`` then ``solve``); the primal solution lands in the preallocated
``x`` array. Backends: ``gi`` (the default: an in-house compiled Goldfarb–Idnani
dual active set, :mod:`robocrane.control.dualqp`), ``daqp`` (dual active set; workspace reused),
``proxqp`` (proxsuite dense, warm-started), ``osqp`` (OSQP's persistent
interface with tightened tolerances and warm start; the CSC pattern is dense
so values update in place). Infinite bounds are passed as ±:data:`INF`.

Solver profiles (``solvers/*.toml``)::

    name = "daqp"
    backend = "daqp"          # gi | daqp | proxqp | osqp
    [settings]                # passed to the backend (names as the backend spells them)
    primal_tol = 1e-9
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from robocrane.config import Table, read_toml
from robocrane.control.dualqp import GI_OK, SETTINGS, gi_solve, workspace_sizes
from robocrane.errors import ConfigError
from robocrane.plausible import SOLVER as SOLVER_RANGES
from robocrane.resources import shipped_dir

FloatArray = NDArray[np.float64]
Backend = Literal["gi", "daqp", "proxqp", "osqp"]
BACKENDS: tuple[Backend, ...] = ("gi", "daqp", "proxqp", "osqp")
INF = 1e20
DEFAULT_SOLVER = "gi"
"""The profile the controller uses unless told otherwise (solvers/README.md: why)."""

STATUS_OK = 0
STATUS_FAILED = 1

SOLVERS_DIR = shipped_dir("solvers")


class SolverProfileError(ConfigError):
    """A solver profile file is malformed."""


@dataclass(frozen=True)
class SolverProfile:
    """A QP backend and its settings (from ``solvers/NAME.toml``)."""

    name: str
    backend: Backend
    settings: dict[str, float | int | bool] = field(default_factory=dict)
    source: str = ""


_KNOWN_SETTINGS: dict[str, tuple[str, ...]] = {
    "gi": ("primal_tol", "iter_limit", "dependency_tol"),
    "daqp": ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol", "cycle_tol",
             "iter_limit", "eps_prox", "eta_prox", "rho_soft", "rel_subopt", "abs_subopt",
             "sing_tol", "refactor_tol"),
    "proxqp": ("eps_abs", "eps_rel", "max_iter", "max_iter_in", "verbose", "check_duality_gap",
               "eps_duality_gap_abs", "eps_duality_gap_rel"),
    "osqp": ("eps_abs", "eps_rel", "eps_prim_inf", "eps_dual_inf", "max_iter", "polishing",
             "polish_refine_iter", "rho", "sigma", "alpha", "adaptive_rho", "scaling",
             "check_termination", "warm_starting", "verbose"),
}


def load_solver_profile(path_or_name: str | Path) -> SolverProfile:
    """Load ``solvers/NAME.toml`` (a path, or a shipped profile's name)."""
    p = Path(path_or_name)
    if not p.exists() and p.suffix != ".toml" and len(p.parts) == 1:
        p = SOLVERS_DIR / f"{path_or_name}.toml"
    root = Table(read_toml(p, SolverProfileError), str(p), "", SolverProfileError, SOLVER_RANGES)
    name = root.string("name")
    backend = root.string("backend", choices=BACKENDS)
    root.string("description", "")
    st = root.table("settings", required=False)
    settings: dict[str, float | int | bool] = {}
    for key in list(st.data):
        if key not in _KNOWN_SETTINGS[backend]:
            raise st.fail(key, f"unknown {backend} setting (known: "
                          f"{', '.join(_KNOWN_SETTINGS[backend])})")
        v = st.raw(key)
        if isinstance(v, bool):
            settings[key] = v
        elif isinstance(v, int):
            settings[key] = st.integer(key, minimum=0)
        else:
            settings[key] = st.number(key, nonnegative=True)
    st.finish()
    root.finish()
    return SolverProfile(name, backend, settings, str(p))  # type: ignore[arg-type]


class QPSolver(Protocol):
    """A persistent solver for a QP of fixed structure (see the module docstring).

    Bounds are stacked: ``lower``/``upper`` have ``n + m`` entries, the first
    ``n`` bound the variables, the other ``m`` the rows of ``C`` (DAQP's own
    layout), already clipped to ±:data:`INF`.
    """

    name: str
    x: FloatArray
    iterations: int
    solve_time_s: float

    def setup(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> None: ...

    def solve(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> int:
        """Take the (updated) data and solve; returns a status (0 = solved)."""
        ...


class GoldfarbIdnaniSolver:
    """The in-house compiled dual active-set solver (:mod:`robocrane.control.dualqp`).

    Settings: ``primal_tol`` (largest violation left, scaled by the constraint
    normal's length), ``iter_limit``, ``dependency_tol`` (relative size below
    which an entering normal counts as dependent on the active ones). The
    controller calls :func:`~robocrane.control.dualqp.gi_solve` directly from its
    compiled QP preparation when this backend is chosen (one call per cycle).
    """

    def __init__(self, settings: dict[str, Any] | None = None) -> None:
        self.name = "gi"
        merged = {"primal_tol": 1e-9, "iter_limit": 1000, "dependency_tol": 1e-12,
                  **(settings or {})}
        self.settings = np.array([float(merged[k]) for k in SETTINGS])
        self.x = np.zeros(0)
        self.iterations = 0
        self.solve_time_s = 0.0
        self.ws = np.zeros(0)
        self.iws = np.zeros(0, dtype=np.int64)

    def setup(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> None:
        nf, ni = workspace_sizes(h.shape[0], c.shape[0])
        self.ws = np.zeros(nf)
        self.iws = np.zeros(ni, dtype=np.int64)
        self.x = np.zeros(h.shape[0])
        self.scratch = np.zeros(h.shape[0])

    def solve(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> int:
        t0 = time.perf_counter()
        status, iters = gi_solve(h, g, c, lower, upper, self.scratch, self.ws, self.iws,
                                 self.settings)
        self.solve_time_s = time.perf_counter() - t0
        self.iterations = iters
        if status != GI_OK or not math.isfinite(float(self.scratch.sum())):
            return STATUS_FAILED
        self.x[:] = self.scratch
        return STATUS_OK


class DaqpSolver:
    """DAQP (dual active set) through its reusable ``daqp.Model`` workspace."""

    def __init__(self, settings: dict[str, Any] | None = None) -> None:
        import daqp

        self.name = "daqp"
        self._settings = {"primal_tol": 1e-9, **(settings or {})}
        self._model = daqp.Model()
        self.x = np.zeros(0)
        self.iterations = 0
        self.solve_time_s = 0.0

    def setup(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> None:
        self._model.setup(h, g, c, upper, lower)
        st = self._model.settings
        for k, v in self._settings.items():
            st[k] = v
        self._model.settings = st
        self.x = np.zeros(h.shape[0])

    def solve(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> int:
        t0 = time.perf_counter()
        self._model.update(H=h, f=g, A=c, bupper=upper, blower=lower)
        x, _f, flag, info = self._model.solve()
        self.solve_time_s = time.perf_counter() - t0
        self.iterations = int(info["iterations"])
        if flag <= 0 or not math.isfinite(float(x.sum())):
            return STATUS_FAILED
        self.x[:] = x
        return STATUS_OK


class ProxqpSolver:
    """proxsuite's dense ProxQP, updated in place (preconditioner refreshed each solve)."""

    def __init__(self, settings: dict[str, Any] | None = None) -> None:
        self.name = "proxqp"
        self._settings = {"eps_abs": 1e-9, "eps_rel": 0.0, **(settings or {})}
        self.x = np.zeros(0)
        self.iterations = 0
        self.solve_time_s = 0.0

    def setup(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> None:
        from proxsuite import proxqp

        n, m = h.shape[0], c.shape[0]
        self._n = n
        self._qp = proxqp.dense.QP(n, 0, m, True)
        for k, v in self._settings.items():
            setattr(self._qp.settings, k, v)
        # warm-starting from the previous result stalls (max-iteration failures on
        # recorded crane QPs once the active set changes); the equality-constrained
        # initial guess solved all of them
        self._qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        self._qp.init(h, g, None, None, c, lower[n:], upper[n:], lower[:n], upper[:n])
        # proxsuite 0.8 can crash when the first call after init is an update: solve once now
        self._qp.solve()
        self._solved = proxqp.QPSolverOutput.PROXQP_SOLVED
        self.x = np.zeros(n)

    def solve(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> int:
        n = self._n
        t0 = time.perf_counter()
        self._qp.update(H=h, g=g, C=c, l=lower[n:], u=upper[n:], l_box=lower[:n],
                        u_box=upper[:n], update_preconditioner=True)
        self._qp.solve()
        self.solve_time_s = time.perf_counter() - t0
        res = self._qp.results
        self.iterations = int(res.info.iter)
        if res.info.status != self._solved or not math.isfinite(float(res.x.sum())):
            return STATUS_FAILED
        self.x[:] = res.x
        return STATUS_OK


class OsqpSolver:
    """OSQP's persistent interface: dense CSC pattern, values updated in place, warm start.

    OSQP's default tolerances let constraints slip by ~1e-2; the defaults here
    are tightened (1e-8), and the controller re-checks the result exactly
    anyway. Polishing is off: OSQP 1.x prints a line to stdout on every solve
    whose polish finds no active set, which has no place in a control cycle.
    The variable bounds become identity rows on top of C.
    """

    def __init__(self, settings: dict[str, Any] | None = None) -> None:
        self.name = "osqp"
        self._settings = {"eps_abs": 1e-8, "eps_rel": 1e-8, "polishing": False,
                          "warm_starting": True, "verbose": False, "max_iter": 20000,
                          **(settings or {})}
        self.x = np.zeros(0)
        self.iterations = 0
        self.solve_time_s = 0.0

    def setup(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> None:
        import osqp
        from scipy import sparse

        n, m = h.shape[0], c.shape[0]
        self._n = n
        # dense patterns: every entry is structural, so Px/Ax keep their positions;
        # the upper triangle of P in CSC (column-major, rows sorted) order
        self._p_rows = np.array([i for j in range(n) for i in range(j + 1)])
        self._p_cols = np.array([j for j in range(n) for _ in range(j + 1)])
        p_csc = sparse.csc_matrix((np.ones(len(self._p_rows)), (self._p_rows, self._p_cols)),
                                  shape=(n, n))
        a_csc = sparse.csc_matrix(np.ones((n + m, n)))
        self._a = np.empty((n + m, n))
        self._a[:n] = np.eye(n)
        self._px = np.empty(len(self._p_rows))
        self._ax = np.empty((n, n + m))
        self._fill(h, c)
        p_csc.data[:] = self._px
        a_csc.data[:] = self._ax.ravel()
        self._solver = osqp.OSQP()
        self._solver.setup(p_csc, np.array(g), a_csc, lower, upper, **self._settings)
        self.x = np.zeros(n)

    def _fill(self, h: FloatArray, c: FloatArray) -> None:
        self._px[:] = h[self._p_rows, self._p_cols]
        self._a[self._n:] = c
        self._ax[:] = self._a.T  # column-major values of A

    def solve(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> int:
        self._fill(h, c)
        t0 = time.perf_counter()
        self._solver.update(q=g, l=lower, u=upper, Px=self._px, Ax=self._ax.ravel())
        res = self._solver.solve(raise_error=False)
        self.solve_time_s = time.perf_counter() - t0
        self.iterations = int(res.info.iter)
        if res.info.status_val not in (1, 2) or res.x is None or not np.all(np.isfinite(res.x)):
            return STATUS_FAILED  # 1 solved, 2 solved inaccurate (the exact check follows)
        self.x[:] = res.x
        return STATUS_OK


class RebuildSolver:
    """``qpsolvers.solve_qp`` called afresh every cycle (no persistence): the baseline.

    This is what a straightforward implementation does; with OSQP it rebuilds
    the problem (a sparse factorisation) on every call.
    """

    def __init__(self, solver: str = "osqp", settings: dict[str, Any] | None = None) -> None:
        self.name = f"qpsolvers:{solver} (rebuilt per call)"
        self._solver = solver
        self._settings = dict(settings or {})
        self.x = np.zeros(0)
        self.iterations = 0
        self.solve_time_s = 0.0

    def setup(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> None:
        self.x = np.zeros(h.shape[0])

    def solve(self, h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
              upper: FloatArray) -> int:
        import qpsolvers

        n = h.shape[0]
        lo, hi = lower[n:], upper[n:]
        fin_hi, fin_lo = hi < INF, lo > -INF
        big_g = np.vstack([c[fin_hi], -c[fin_lo]])
        big_h = np.concatenate([hi[fin_hi], -lo[fin_lo]])
        t0 = time.perf_counter()
        with warnings.catch_warnings():  # qpsolvers warns about dense input on every call
            warnings.simplefilter("ignore")
            x = qpsolvers.solve_qp(h, g, big_g, big_h, lb=lower[:n],
                                   ub=np.minimum(upper[:n], 1e9), solver=self._solver,
                                   **self._settings)
        self.solve_time_s = time.perf_counter() - t0
        if x is None or not np.all(np.isfinite(x)):
            return STATUS_FAILED
        self.x[:] = x
        return STATUS_OK


def make_solver(profile: SolverProfile | str | Path) -> QPSolver:
    """A fresh persistent solver for a profile (or a profile file/name)."""
    prof = profile if isinstance(profile, SolverProfile) else load_solver_profile(profile)
    cls = {"gi": GoldfarbIdnaniSolver, "daqp": DaqpSolver, "proxqp": ProxqpSolver,
           "osqp": OsqpSolver}[prof.backend]
    return cls(dict(prof.settings))  # type: ignore[return-value]
