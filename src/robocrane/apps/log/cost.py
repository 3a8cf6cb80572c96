"""What logging costs the control cycle: ``python -m robocrane.apps.log.cost [CYCLES]``.

Runs the controller on the simulated crane (servo on, the operator pushing along
X) twice in one process: without a recorder, then with one (a ring large enough
that nothing waits or drops). Prints the median, p99 and worst of the cycle
(``Controller.step``) in both runs and of :meth:`SessionRecorder.record` (the
cycle-side cost of logging), and the log's size per minute of session.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _unused() -> Any:
    from robocrane.apps.simulate import simulate

    ctls: list[Any] = []
    simulate("nist-large", [(0.0, "button", "servo"), (0.0, "input", [0.3, 0, 0, 0, 0, 0.1])],
             duration_s=0.002, payload_mass=150.0, on_controller=ctls.append)
    return ctls[0]


def measure(cycles: int = 20000) -> dict[str, Any]:
    from robocrane.apps.log.recorder import SessionRecorder
    from robocrane.apps.simulate import simulate

    perf = time.perf_counter
    out: dict[str, Any] = {"cycles": cycles}
    with tempfile.TemporaryDirectory() as td:
        for label in ("without_log", "with_log"):
            tr_holder: list[Any] = []
            simulate("nist-large", [(0.0, "button", "servo"),
                                    (0.0, "input", [0.3, 0, 0, 0, 0, 0.1])],
                     duration_s=0.001, payload_mass=150.0, on_controller=tr_holder.append)
            ctl = tr_holder[0]
            clock = ctl.devices.clock
            rec = None
            if label == "with_log":
                rec = SessionRecorder(Path(td) / "cost.mcap", ctl, kind="bench",
                                      capacity=cycles + 16, on_full="drop")
            step = np.empty(cycles)
            cost = np.empty(cycles)
            t_next = clock.now()
            for k in range(cycles):
                t0 = perf()
                st = ctl.step()
                t1 = perf()
                if rec is not None:
                    rec.record(st)
                cost[k] = perf() - t1
                step[k] = t1 - t0
                t_next += ctl.dt
                clock.sleep_until(t_next)
            out[f"cycle_{label}_us"] = _stats(step)
            if rec is not None:
                r = rec.close()
                out["record_us"] = _stats(cost)
                out["dropped_rows"] = r.dropped_rows
                out["log_bytes"] = r.bytes
                out["log_mb_per_min"] = r.bytes / 1e6 * 60.0 / (cycles * ctl.dt)
                out["writer_wall_s"] = r.writer_wall_s
    return out


def _stats(x: np.ndarray) -> dict[str, float]:
    us = x * 1e6
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(us.max())}


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    print(json.dumps(measure(n), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
