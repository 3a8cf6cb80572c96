"""The QP declared once: the block table's layout, each block's fill kernel (its rows and
nothing else, the parameters it declares), and the compiled fill against the readable
numpy reference on seeded random and recorded states, both solved with DAQP."""

from __future__ import annotations

import ast
import inspect
import textwrap

import numpy as np
import pytest

from robocrane.control.core import qp
from robocrane.control.core.state import STATE, StatePack
from robocrane.control.solvers import INF
from robocrane.crane import Crane
from robocrane.poses import pose_from_xyzrpy

from ..conftest import random_poses


def test_the_table_generates_the_layout() -> None:
    starts = [qp.ROW_START[b.name] for b in qp.BLOCKS]
    sizes = [b.rows for b in qp.BLOCKS]
    assert starts == list(np.cumsum([0, *sizes[:-1]]))
    assert qp.N_ROWS == sum(sizes) == len(qp.ROW_BLOCK)
    for k, b in enumerate(qp.BLOCKS):
        rows = qp.ROW_BLOCK[qp.ROW_START[b.name]:qp.ROW_START[b.name] + b.rows]
        assert np.all(rows == k)
    assert qp.STATUS_NAMES[: len(qp.BLOCKS)] == tuple(b.name for b in qp.BLOCKS)
    assert len(set(qp.STATUS_NAMES)) == len(qp.STATUS_NAMES)
    # the state's QP arrays have the table's sizes; every declared parameter is a field
    fields = STATE["qp"].fields
    assert fields["c"][0].shape == (qp.N_ROWS, qp.N_VARS)
    assert fields["lower"][0].shape == (qp.N_VARS + qp.N_ROWS,)
    declared = {name for b in qp.BLOCKS for name in b.reads}
    assert declared <= set(qp.QP_PARAMS.names or ())
    assert [p.name for p in qp.PARAMS] == list(qp.QP_PARAMS.names or ())


def _params_read(fn: object) -> set[str]:
    """The ``p.<name>`` fields a fill kernel's source reads — itself and the module's
    kernels it hands ``p`` to (the dampers' shared bounds)."""
    src = textwrap.dedent(inspect.getsource(fn.py_func))  # type: ignore[attr-defined]
    tree = ast.parse(src)
    read = {n.attr for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "p"}
    for call in ast.walk(tree):
        if (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)
                and any(isinstance(a, ast.Name) and a.id == "p" for a in call.args)):
            helper = getattr(qp, call.func.id, None)
            if helper is not None and hasattr(helper, "py_func"):
                read |= _params_read(helper)
    return read


def _random_records(rng: np.random.Generator) -> tuple[np.recarray, np.recarray, np.recarray]:
    """A QP record, a command record and a parameter record with random contents (as
    numpy records with attribute access, for the kernels' Python source)."""
    state = np.zeros(1, STATE)
    q = state["qp"].view(np.recarray)[0]
    cmd = state["cmd"].view(np.recarray)[0]
    for arr in (q.w_mat, q.j_t, q.attach_r, q.plane_n, q.plane_dist, q.t_lo_est, q.t_hi_est,
                q.clear_grad, q.clear_d, cmd.xi_des, cmd.xi_prev, cmd.lspeed_prev):
        arr[...] = rng.normal(size=arr.shape)
    q.n_clear = 5
    params = np.zeros(1, qp.QP_PARAMS).view(np.recarray)[0]
    for name in qp.QP_PARAMS.names or ():
        params[name] = rng.uniform(0.1, 2.0)
    return q, cmd, params


@pytest.mark.parametrize("block", qp.BLOCKS, ids=[b.name for b in qp.BLOCKS])
def test_each_block_writes_exactly_its_rows(block: qp.ConstraintBlock) -> None:
    """The fill kernel's Python source on views of exactly its rows (numpy bounds-checks
    every index there): it writes every entry of its rows, nothing else, and reads
    the parameters it declares."""
    rng = np.random.default_rng(50)
    q, cmd, params = _random_records(rng)
    c = np.full((qp.N_ROWS, qp.N_VARS), np.nan)
    lo = np.full(qp.N_ROWS, np.nan)
    hi = np.full(qp.N_ROWS, np.nan)
    a = qp.ROW_START[block.name]
    n = block.rows
    block.fill.py_func(c[a:a + n], lo[a:a + n], hi[a:a + n], q, cmd, params)
    assert not np.isnan(c[a:a + n]).any() and not np.isnan(lo[a:a + n]).any()
    assert not np.isnan(hi[a:a + n]).any()
    outside = np.ones(qp.N_ROWS, dtype=bool)
    outside[a:a + n] = False
    assert np.isnan(c[outside]).all() and np.isnan(lo[outside]).all()
    assert _params_read(block.fill) == set(block.reads)


def test_an_overrunning_block_is_caught() -> None:
    """The newcomer's off-by-one (a block that declares six rows and fills seven) fails
    the rows test loudly instead of overwriting its neighbour."""
    from robocrane._jit import kernel

    @kernel(error_model="python")
    def fill_seven(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
        for i in range(7):
            for j in range(c.shape[1]):
                c[i, j] = 0.0
            lower[i] = -p.cable_speed_m_s
            upper[i] = p.cable_speed_m_s

    bad = qp.ConstraintBlock("cable-speed", 6, fill_seven, ("cable_speed_m_s",))
    with pytest.raises(IndexError):
        test_each_block_writes_exactly_its_rows(bad)


def _compare(h_c: np.ndarray, g_c: np.ndarray, c_c: np.ndarray, lo_c: np.ndarray,
             hi_c: np.ndarray, inputs: qp.QPInputs) -> None:
    h, g, c, lo, hi = qp.reference_qp(inputs)
    scale = max(1.0, float(np.abs(h).max()))
    np.testing.assert_allclose(h_c, h, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(g_c, g, rtol=0, atol=1e-12 * max(1.0, float(np.abs(g).max())))
    np.testing.assert_allclose(c_c, c, rtol=0, atol=1e-12 * max(1.0, float(np.abs(c).max())))
    for a, b in ((lo_c, lo), (hi_c, hi)):
        finite = np.abs(b) < INF
        assert np.array_equal(np.abs(a) >= INF, ~finite)
        np.testing.assert_allclose(a[finite], b[finite], rtol=1e-12, atol=1e-12)


def _solve_both(tq: qp.TwistQP, inputs: qp.QPInputs) -> None:
    """The compiled QP and the reference, each solved by DAQP through qpsolvers: the
    same solution."""
    import qpsolvers

    ref = qp.reference_problem(inputs)
    got = tq.compiled_problem()
    x_ref = qpsolvers.solve_problem(ref, solver="daqp")
    x_got = qpsolvers.solve_problem(got, solver="daqp")
    assert x_ref.found and x_got.found
    np.testing.assert_allclose(x_got.x, x_ref.x, rtol=1e-9, atol=1e-9)


def test_compiled_fill_matches_the_reference_on_random_states(large: Crane) -> None:
    """Seeded random poses, twists, limits, load cells and clearance rows: the compiled
    ``prepare`` fills what :func:`reference_qp` builds from its inputs, to 1e-12."""
    from robocrane._jit import entry_point
    from robocrane.control.cycle import Cycle
    from robocrane.control.settings import ControllerSettings
    from robocrane.control.solvers import make_solver

    rng = np.random.default_rng(51)
    s = ControllerSettings()
    cyc = Cycle(large, s, make_solver("daqp"), 300.0, np.array([0.1, 0.0, 0.4]), None,
                force_channel=None, load_cells=((1, 2, 3, 4, 5, 6), 0.0, 1e-3),
                has_analog=True)
    prepare = entry_point(qp.prepare_stage, cyc.pack.array)
    q = cyc.pack.record("qp")
    cmd = cyc.pack.record("cmd")
    solved = 0
    for pose in random_poses(large, rng, 40, payload_mass=300.0):
        cyc.pose_cmd[:] = pose
        cyc.xi_des[:] = rng.normal(size=6) * [0.2, 0.2, 0.2, 0.1, 0.1, 0.1]
        if rng.random() < 0.2:
            cyc.xi_des[:] = 0.0  # no command: d is undefined, the reference says zero
        cyc.xi_prev[:] = rng.normal(size=6) * 0.05
        cyc.lspeed_prev[:] = rng.normal(size=6) * 0.05
        cyc.t_meas[:] = rng.uniform(100.0, 3000.0, 6)
        k = int(rng.integers(0, qp.MAX_CLEARANCE_ROWS + 1))
        q["n_clear"] = k
        cyc.clear_grad[:] = rng.normal(size=cyc.clear_grad.shape)
        cyc.clear_d[:] = rng.uniform(-0.05, 0.5, qp.MAX_CLEARANCE_ROWS)
        assert prepare(cyc.pack.array) == 0
        tq = cyc.qp
        inputs = tq.inputs(cmd, cyc.weights, cyc.qp_params)
        assert len(inputs.clear_d) == k
        _compare(tq.h, tq.g, tq.c, tq.lower, tq.upper, inputs)
        if solved < 10:
            _solve_both(tq, inputs)
            solved += 1


@pytest.mark.slow
def test_compiled_fill_matches_the_reference_on_recorded_states() -> None:
    """States recorded from a closed-loop run on the simulated crane (moves in several
    frames, near the work table so clearance rows are in use, force control)."""
    pytest.importorskip("mujoco")
    from robocrane.apps.simulate import simulate

    recorded: list[tuple[tuple[np.ndarray, ...], qp.QPInputs]] = []

    def hook(ctl) -> None:  # type: ignore[no-untyped-def]
        cyc = ctl.cycle
        solve = cyc.solve_qp

        def recording(d_safe: float, number: int) -> bool:
            ok = solve(d_safe, number)
            if number % 25 == 0:
                tq = cyc.qp
                arrays = tuple(a.copy() for a in (tq.h, tq.g, tq.c, tq.lower, tq.upper))
                recorded.append((arrays, tq.inputs(cyc.pack.record("cmd"), cyc.weights,
                                                   cyc.qp_params)))
            return ok

        cyc.solve_qp = recording

    timeline = [(0.0, "button", "servo"), (0.05, "input", [0.2, -0.1, 1.0, 0.0, 0.0, 0.2]),
                (1.2, "input", [0.5, 0.3, 0.3, 0.0, 0.0, -0.3]),
                (1.8, "frame", "platform"), (1.8, "input", [0.0, 0.3, 0.2, 0.5, 0.0, 0.0]),
                (2.4, "input", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), (2.5, "button", 6)]
    simulate("nist-large", timeline, duration_s=3.2, payload_mass=250.0,
             start_pose=pose_from_xyzrpy(0.6, -0.3, 4.77, 0.0, 0.0, 0.0), on_controller=hook)
    assert len(recorded) > 50
    assert any(len(inp.clear_d) > 0 for _a, inp in recorded)
    for k, (arrays, inputs) in enumerate(recorded):
        _compare(*arrays, inputs)
        if k % 10 == 0:
            tq = qp.TwistQP.__new__(qp.TwistQP)
            tq.h, tq.g, tq.c, tq.lower, tq.upper = arrays
            _solve_both(tq, inputs)


def test_the_problem_is_a_qpsolvers_problem(large: Crane) -> None:
    """``TwistQP.as_problem`` is a ``qpsolvers.Problem`` any backend can take (here its
    Hessian's condition number, and a solve with two backends)."""
    import qpsolvers

    from robocrane.control.cycle import Cycle
    from robocrane.control.settings import ControllerSettings
    from robocrane.control.solvers import make_solver

    cyc = Cycle(large, ControllerSettings(), make_solver("gi"), 100.0, np.zeros(3), None,
                force_channel=None, load_cells=((), 0.0, 1e-3), has_analog=False)
    cyc.xi_des[:] = [0.1, 0.0, -0.05, 0.0, 0.02, 0.0]
    qp.prepare_stage(cyc.pack.array)
    prob = cyc.qp.as_problem(cyc.pack.record("cmd"), cyc.weights, cyc.qp_params)
    assert isinstance(prob, qpsolvers.Problem)
    assert np.isfinite(np.linalg.cond(prob.P))
    a = qpsolvers.solve_problem(prob, solver="daqp")
    b = qpsolvers.solve_problem(prob, solver="proxqp", eps_abs=1e-10, eps_rel=0.0)
    np.testing.assert_allclose(a.x, b.x, atol=1e-6)
    assert a.x[:6] @ cyc.xi_des > 0.0  # it moves the way it was asked


def test_state_views_are_the_records_fields() -> None:
    pk = StatePack()
    c = pk.view("qp.c")
    assert c.shape == (qp.N_ROWS, qp.N_VARS) and c.flags.c_contiguous and c.flags.writeable
    c[3, 4] = 7.0
    assert pk.array["qp"]["c"][0, 3, 4] == 7.0
    n = pk.view("qp.n_clear", 3)
    assert n.shape == (1,) and pk.record("qp")["n_clear"] == 3
    with pytest.raises(ValueError):
        pk.view("qp.no_such_field")


@pytest.mark.parametrize("block", ["tension", "upper-plane", "clearance"])
def test_a_damper_met_at_speed_brakes_at_the_acceleration_limits(block: str) -> None:
    """A damper whose row was moving towards (or past) its limit with the last twist asks
    for no more than one cycle's braking along the path at the platform's acceleration
    limits — the braking twist ``(1 − κ)·ξ_prev`` meets every row's bound and changes no
    component by more than its limit allows; at rest the plain damper bound holds;
    standing still is always allowed."""
    rng = np.random.default_rng(3)
    q, cmd, p = _random_records(rng)
    p.damper_gain = 0.05
    q.t_lo_est[:] = p.t_lo_n + 10.0           # inside the band: the plain damper binds...
    q.t_hi_est[:] = p.t_hi_n - 10.0
    q.plane_dist[:] = p.min_plane_distance_m + 0.5
    q.clear_d[:] = p.clearance_m + 0.5
    spec = next(b for b in qp.BLOCKS if b.name == block)
    n = min(spec.rows, 5)
    c = np.zeros((spec.rows, qp.N_VARS))
    lo = np.zeros(spec.rows)
    hi = np.zeros(spec.rows)
    for xi_prev in (np.zeros(6), rng.normal(size=6)):
        cmd.xi_prev[:] = xi_prev
        spec.fill.py_func(c, lo, hi, q, cmd, p)
        acc = np.array([p.platform_accel_m_s2] * 3 + [p.platform_angular_accel_rad_s2] * 3)
        rate = c[:n, :6] @ xi_prev
        share = min(1.0, float(np.min(p.dt_s * acc / np.maximum(np.abs(xi_prev), 1e-300))))
        step = share * np.abs(rate)
        braking = (1.0 - share) * xi_prev
        assert np.all(np.abs(braking - xi_prev) <= p.dt_s * acc * (1 + 1e-12))
        assert np.all(c[:n, :6] @ braking >= lo[:n] - 1e-12)
        plain_lo = np.minimum(p.damper_gain * -10.0 if block == "tension" else
                              p.damper_gain * -0.5, 0.0)
        np.testing.assert_allclose(lo[:n], np.minimum(plain_lo, rate + step))
        assert np.all(lo[:n] <= 0.0) and np.all(hi[:n] >= 0.0)  # zero motion is feasible
        if not xi_prev.any():
            np.testing.assert_allclose(lo[:n], plain_lo)
    # fast towards the limit: the bound is the braking one, well below the plain damper's
    k = int(np.argmax(np.abs(c[0, :6])))
    cmd.xi_prev[:] = 0.0
    cmd.xi_prev[k] = -50.0 * np.sign(c[0, k])
    spec.fill.py_func(c, lo, hi, q, cmd, p)
    assert lo[0] < plain_lo
