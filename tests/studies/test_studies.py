"""Workspace, orientation and design studies: volumes, engines, files, study files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robocrane.apps.cli import main
from robocrane.studies import evaluate
from robocrane.studies.engines import DaskEngine, LocalEngine, ProcessEngine, make_engine
from robocrane.studies.grid import PoseGrid
from robocrane.studies.output import load_result, write_outputs
from robocrane.studies.runner import boundary_mask, run_study
from robocrane.studies.spec import StudyError, load_study, load_study_data

from .conftest import ROOT

EXAMPLES = ROOT / "examples" / "studies"
MODEL = str(ROOT / "models" / "nist-large.toml")


def workspace_data(cells=(12, 12, 12), **extra) -> dict:
    data = {
        "study": {"name": "ws-test", "kind": "workspace", "model": MODEL},
        "grid": {"x_m": [-2.0, 2.0], "y_m": [-2.0, 2.2], "z_m": [0.5, 6.0],
                 "cells": list(cells)},
        "orientations": {"rpy_rad": [[0.0, 0.0, 0.0], [0.1, 0.0, 0.2]]},
        "payload": {"mass_kg": 855.0, "com_m": [0.0, 0.0, 0.5]},
    }
    data.update(extra)
    return data


def test_feasible_volume_converges_and_matches_monte_carlo(crane) -> None:
    volumes = []
    for n in (12, 24, 48):
        study = load_study_data(workspace_data((n, n, n)), "<test>")
        res = run_study(study)
        volumes.append(res.summary["cases"][0]["feasible_volume"])
    d1, d2 = abs(volumes[1] - volumes[0]), abs(volumes[2] - volumes[1])
    assert d2 < d1  # refining the grid settles the volume
    assert d2 < 0.02 * volumes[2]  # stated tolerance: 2 % between 24³ and 48³ cells
    # independent estimate: uniform random poses in the same box (seeded)
    rng = np.random.default_rng(2024)
    n = 200_000
    lo, hi = np.array([-2.0, -2.0, 0.5]), np.array([2.0, 2.2, 6.0])
    q = np.zeros((n, 6))
    q[:, :3] = lo + (hi - lo) * rng.random((n, 3))
    r = evaluate(crane, q, 855.0, (0.0, 0.0, 0.5))
    box = float(np.prod(hi - lo))
    p = r.feasible.mean()
    mc = p * box
    sigma = box * np.sqrt(p * (1 - p) / n)
    assert abs(mc - volumes[2]) < 4 * sigma + 0.01 * volumes[2]


def test_maps_match_the_evaluator(crane) -> None:
    study = load_study_data(workspace_data((6, 7, 8)), "<test>")
    res = run_study(study)
    case = study.cases[1]
    r = evaluate(crane, case.grid.poses(), 855.0, (0.0, 0.0, 0.5))
    np.testing.assert_array_equal(res.status[1].ravel(), r.status)
    np.testing.assert_array_equal(res.min_margin[1].ravel(), r.min_margin)
    np.testing.assert_array_equal(res.limiting[1].ravel(), r.limiting_cable)
    np.testing.assert_array_equal(res.max_tension[1].ravel(), r.max_tension)
    assert res.feasible.shape == (2, 6, 7, 8)
    c = res.summary["cases"][1]
    assert c["feasible_cells"] == int(r.feasible.sum())
    assert c["feasible_volume"] == pytest.approx(r.feasible.sum() * study.grid.cell_volume)


def test_boundary_mask() -> None:
    feas = np.zeros((5, 5, 5), dtype=bool)
    feas[1:4, 1:4, 1:4] = True
    mask, faces = boundary_mask(feas)
    assert mask.sum() == 26  # the 3×3×3 block without its centre
    assert sum(faces) == 6 * 9


@pytest.mark.slow
def test_engines_give_identical_results() -> None:
    study = load_study_data(workspace_data((40, 40, 40)), "<test>")
    ref = run_study(study, LocalEngine())
    assert ref.summary["tasks"] > 2
    from distributed import LocalCluster

    from robocrane.studies.engines import LOOPBACK_HTTP

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, scheduler_kwargs=LOOPBACK_HTTP)
    engines = [ProcessEngine(2), DaskEngine(local_workers=2),
               DaskEngine(scheduler=cluster.scheduler_address)]
    try:
        for engine in engines:
            res = run_study(study, engine)
            assert res.summary["tasks"] > 2
            for name in ("min_margin", "max_tension", "limiting", "status"):
                np.testing.assert_array_equal(getattr(res, name), getattr(ref, name))
            assert res.summary["cases"] == ref.summary["cases"]
    finally:
        for engine in engines:
            engine.close()
        cluster.close()


def test_make_engine_rejects_bad_options() -> None:
    from robocrane.studies.engines import EngineError

    with pytest.raises(EngineError):
        make_engine(workers=2, dask_local=2)
    with pytest.raises(EngineError):
        make_engine(workers=0)
    with pytest.raises(EngineError):
        make_engine(scheduler="localhost:8786")
    assert isinstance(make_engine(), LocalEngine)


def test_outputs_written_and_reload(tmp_path: Path) -> None:
    data = workspace_data((10, 10, 9))
    data["payload"]["mass_kg"] = [0.0, 855.0]
    study = load_study_data(data, "<test>")
    res = run_study(study)
    files = write_outputs(res, tmp_path, max_plots=2)
    assert len(files["plots"]) == 3  # two cases and the payload sweep
    for p in files["plots"]:
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    back = load_result(files["data"])
    for name in ("min_margin", "max_tension", "limiting", "status"):
        a, b = getattr(res, name), getattr(back, name)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    for i in range(3):
        np.testing.assert_array_equal(res.axes[i], back.axes[i])
    assert back.labels == res.labels and back.axis_names == ("x", "y", "z")
    summary = json.loads(Path(files["summary"]).read_text())
    assert summary == back.summary
    for c in summary["cases"]:
        feas = back.status[c["case"]] == 0
        assert c["feasible_cells"] == int(feas.sum())
        assert c["feasible_fraction"] == pytest.approx(feas.mean())
        assert c["min_margin_n"] == pytest.approx(back.min_margin[c["case"]][feas].min())
        assert c["max_tension_n"] == pytest.approx(back.max_tension[c["case"]][feas].max())


def test_orientation_study() -> None:
    data = {
        "study": {"name": "or-test", "kind": "orientation", "model": "nist-large"},
        "grid": {"rx_rad": [-0.5, 0.5], "ry_rad": [-0.5, 0.5], "rz_rad": [-0.6, 0.6],
                 "cells": 10},
        "positions": {"xyz_m": [[0.0, 0.0, 3.0], [1.2, 0.0, 3.0]]},
        "payload": {"mass_kg": 400.0, "com_m": [0.0, 0.0, 0.5]},
    }
    res = run_study(load_study_data(data, "<test>"))
    c0, c1 = res.summary["cases"]
    assert c0["volume_unit"] == "rad³" and res.axis_names == ("rx", "ry", "rz")
    assert 0 < c1["feasible_volume"] < c0["feasible_volume"] <= 1.0 * 1.0 * 1.2
    assert res.feasible[0][5, 5, 5]  # level platform at the centre: feasible


def test_design_sweep_ranks_designs() -> None:
    data = workspace_data((8, 8, 8))
    data["study"]["kind"] = "design"
    data["design"] = {"upper_half_side_m": [2.5, 3.0], "platform_half_side_m": [0.5, 0.75],
                      "objective": "feasible_volume", "top": 2}
    res = run_study(load_study_data(data, "<test>"))
    best = res.summary["best_designs"]
    assert len(best) == 2 and best[0]["score"] >= best[1]["score"]
    cases = res.summary["cases"]
    assert len(cases) == 4 * 2  # 4 designs × 2 orientations
    worst = {}
    for c in cases:
        key = (c["design"]["upper_half_side_m"], c["design"]["platform_half_side_m"])
        worst[key] = min(worst.get(key, np.inf), c["feasible_volume"])
    assert best[0]["score"] == max(worst.values())


def test_example_study_files_load() -> None:
    for path in sorted(EXAMPLES.glob("*.toml")):
        study = load_study(path)
        assert study.cases and study.grid.size > 0


BAD = [
    ("[grid]\nx_m = [0, 1]\n", "study"),
    ('[study]\nname = "x"\nkind = "bogus"\nmodel = "nist-large"\n', "study.kind"),
    ('[study]\nname = "x"\nmodel = "nist-large"\n[grid]\nx_m = [1, 0]\ny_m = [0, 1]\n'
     'z_m = [1, 2]\ncells = 4\n', "grid.x_m"),
    ('[study]\nname = "x"\nmodel = "nist-large"\n[grid]\nx_m = [0, 1]\ny_m = [0, 1]\n'
     'z_m = [1, 2]\ncells = [4, 0, 4]\n', "grid.cells"),
    ('[study]\nname = "x"\nmodel = "nist-large"\ncolour = 1\n[grid]\nx_m = [0, 1]\n'
     'y_m = [0, 1]\nz_m = [1, 2]\ncells = 4\n', "study.colour"),
    ('[study]\nname = "x"\nmodel = "no/such/model.toml"\n', "study.model"),
    ('[study]\nname = "x"\nmodel = "nist-large"\n[grid]\nx_m = [0, 1]\ny_m = [0, 1]\n'
     'z_m = [1, 2]\ncells = 4\n[payload]\nmass_kg = 5000.0\n', "payload.mass_kg"),
    ('[study]\nname = "x"\nmodel = "nist-large"\n[grid]\nx_m = [0, 1]\ny_m = [0, 1]\n'
     'z_m = [1, 2]\ncells = 4\n[payload]\ncom_m = [0, 0]\n', "payload.com_m"),
    ('[study]\nname = "x"\nkind = "design"\nmodel = "nist-large"\n[grid]\nx_m = [0, 1]\n'
     'y_m = [0, 1]\nz_m = [1, 2]\ncells = 4\n[design]\nobjective = "feasible_volume"\n',
     "design"),
    ('[study]\nname = "x"\nkind = "design"\nmodel = "nist-large"\n[grid]\nx_m = [0, 1]\n'
     'y_m = [0, 1]\nz_m = [1, 2]\ncells = 4\n[design]\nexit_offset_m = 9.0\n', "design"),
    ('[study]\nname = "x"\nmodel = "nist-large"\n[grid]\nx_m = [0, 1]\ny_m = [0, 1]\n'
     'z_m = [1, 2]\ncells = 4\n[positions]\nxyz_m = [0, 0, 1]\n', "positions"),
    ('[study\nname = "x"\n', "invalid TOML"),
]


@pytest.mark.parametrize(("text", "field"), BAD, ids=[b[1] for b in BAD])
def test_malformed_study_files_give_clear_errors(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(StudyError) as info:
        load_study(path)
    msg = str(info.value)
    assert str(path) in msg and field in msg
    assert "\n" not in msg


def test_missing_study_file(tmp_path: Path) -> None:
    with pytest.raises(StudyError, match="file not found"):
        load_study(tmp_path / "nope.toml")


def test_cli_run_json_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    study = tmp_path / "s.toml"
    study.write_text(
        f'[study]\nname = "cli"\nmodel = "{MODEL}"\n[grid]\nx_m = [-1, 1]\ny_m = [-1, 1]\n'
        'z_m = [1, 5]\ncells = [6, 6, 8]\n[payload]\nmass_kg = 100.0\n'
    )
    assert main(["study", "run", str(study), "--out", str(tmp_path / "o"), "--json",
                 "--no-plots"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    summary = json.loads(out[0])
    assert summary["cases"][0]["cells"] == 288
    assert (tmp_path / "o" / "cli.npz").exists() and (tmp_path / "o" / "cli.json").exists()

    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nname = "x"\nkind = "nope"\nmodel = "nist-large"\n')
    assert main(["study", "run", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "study.kind" in err[0]
    assert main(["study", "run", str(study), "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_cli_evaluate(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["study", "evaluate", "nist-large", "--pose", "0", "0", "3", "0", "0", "0",
                 "--pose", "0", "0", "0", "0", "0", "0", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["count"] == 2 and data["feasible"] == 1
    home, flat = data["poses"]
    assert home["feasible"] and len(home["tensions_n"]) == 6
    assert not flat["feasible"] and "too_close" in flat["problems"]
    assert main(["study", "evaluate", "nist-large"]) == 2


def test_grid_poses_cover_cell_centres() -> None:
    g = PoseGrid((0, 1, 2), (0.0, 0.0, 1.0), (1.0, 2.0, 2.0), (2, 4, 1), (0, 0, 0, 0.1, 0, 0))
    q = g.poses()
    assert q.shape == (8, 6)
    np.testing.assert_allclose(q[:, 0], [0.25] * 4 + [0.75] * 4)
    np.testing.assert_allclose(q[:4, 1], [0.25, 0.75, 1.25, 1.75])
    np.testing.assert_allclose(q[:, 2], 1.5)
    np.testing.assert_allclose(q[:, 3], 0.1)
    np.testing.assert_array_equal(g.poses(3, 6), q[3:6])
    assert g.cell_volume == pytest.approx(0.25) and g.box_volume == pytest.approx(2.0)


def test_boundary_cells_lie_between_feasible_and_infeasible() -> None:
    res = run_study(load_study_data(workspace_data((10, 10, 10)), "<test>"))
    pts = res.boundary(0)
    assert pts.shape[1] == 3 and len(pts) == res.summary["cases"][0]["boundary_cells"] > 0
    assert np.all((pts >= [-2.0, -2.0, 0.5]) & (pts <= [2.0, 2.2, 6.0]))

