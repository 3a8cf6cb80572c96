"""Offline tension-feasibility studies (``robocrane study …``).

* :func:`evaluate` — tensions and feasibility of N poses at once (the batched
  statics of :mod:`robocrane.statics`), ~10⁷ poses per second on one core;
* workspace, orientation, payload and design studies described by TOML files
  (:func:`load_study`, :func:`run_study`), with maps, volumes, plots, a data file
  that reloads exactly and a JSON summary (:func:`write_outputs`, :func:`load_result`);
* engines: in-process, local processes or Dask (:func:`make_engine`).

Example::

    import robocrane
    from robocrane.studies import evaluate, load_study, run_study, write_outputs

    crane = robocrane.load_crane("nist-large")
    r = evaluate(crane, poses_xyzrpy, payload_mass=400.0, payload_com=(0, 0, 0.5))
    r.feasible, r.min_margin, r.limiting_cable, r.tensions

    res = run_study(load_study("examples/studies/workspace_nist_large.toml"))
    write_outputs(res, "out/ws")
"""

from robocrane.studies.engines import DaskEngine, LocalEngine, ProcessEngine, make_engine
from robocrane.studies.evaluate import STATUS_BITS, BatchResult, evaluate
from robocrane.studies.output import load_result, write_outputs
from robocrane.studies.runner import StudyResult, run_study
from robocrane.studies.spec import Study, StudyError, load_study, load_study_data

__all__ = [
    "STATUS_BITS",
    "BatchResult",
    "DaskEngine",
    "LocalEngine",
    "ProcessEngine",
    "Study",
    "StudyError",
    "StudyResult",
    "evaluate",
    "load_result",
    "load_study",
    "load_study_data",
    "make_engine",
    "run_study",
    "write_outputs",
]
