"""The report's second figure process (granjax/calibration/_figure_worker.py): it draws
the same files as this process, and whatever goes wrong there, the call is made here."""

import math
import os

import numpy as np
import pytest

from granjax.calibration._figure_worker import FigureWorker
from granjax.calibration._figures import plot_tests
from granjax.calibration._labdata import LabTest


def _report_inputs():
    """Two drained and one oedometric test with model curves and scores (no model run)."""
    eps1 = np.linspace(0.0, 0.1, 50)
    tests, curves, fit = [], {}, {}
    for k, p0 in enumerate((100.0, 200.0)):
        q = 3 * p0 * eps1 / (0.01 + eps1)
        data = {"eps1": eps1, "q": q + 2.0 * np.sin(40 * eps1), "epsv": -0.2 * eps1 + eps1 ** 2, "p": p0 + q / 3}
        tests.append(LabTest(id=f"D{k + 1}", kind="drained", data=data, p0=p0, e0=0.7))
        curves[f"D{k + 1}"] = dict(data, q=q)
        fit[f"D{k + 1}"] = {"q": {"R2": 0.98 - 0.01 * k}, "epsv": {"R2": 0.9}}
    sig1 = np.geomspace(10.0, 800.0, 40)
    e = 0.8 - 0.02 * np.log(sig1)
    tests.append(LabTest(id="O1", kind="oedometric", data={"sig1": sig1, "e": e + 1e-3}, p0=10.0, e0=0.8))
    curves["O1"] = {"sig1": sig1, "e": e}
    doc = {"law": "evesque", "fit": fit, "validation": {"O1": {"e": {"R2": 0.95}}}}
    roles = {"D1": "fitted", "D2": "fitted", "O1": "predicted"}
    return doc, tests, roles, {"main": curves}


def test_the_worker_runs_the_call_in_its_own_process():
    with FigureWorker() as worker:
        assert worker.submit(os.getpid).result() != os.getpid()
        # calls submitted before the first returns are answered in turn, each its own
        calls = [worker.submit(math.factorial, n) for n in (7, 8, 9)]
        assert [c.result() for c in calls] == [5040, 40320, 362880]
        assert all(c.ran_in_worker for c in calls)


def test_the_worker_draws_the_same_files_as_this_process(tmp_path):
    doc, tests, roles, curves = _report_inputs()
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir(), there.mkdir()
    local = plot_tests(doc, tests, roles, curves, here)
    with FigureWorker() as worker:
        call = worker.submit(plot_tests, doc, tests, roles, curves, there)
        remote = call.result()
    assert call.ran_in_worker
    assert [p.name for p in remote] == [p.name for p in local] == ["tests_drained.png", "tests_oedometric.png"]
    for a, b in zip(local, remote):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_a_call_the_worker_cannot_make_is_made_here(tmp_path):
    """A worker that is gone, or a call that fails there: the call runs in this process,
    so its value is the same and its error is raised here, from its own code."""
    with FigureWorker() as worker:
        worker._proc.kill()
        worker._proc.wait()
        assert worker.submit(os.getpid).result() == os.getpid()
    with FigureWorker() as worker:
        call = worker.submit(math.sqrt, -1.0)  # fails there, then here
        with pytest.raises(ValueError, match="math domain error"):
            call.result()
        assert call.ran_in_worker is False and call.reply[0] == "error"
        assert worker.submit(os.getpid).result() != os.getpid()  # the worker still serves
    # no process at all (closed): here
    worker = FigureWorker()
    worker.close()
    assert worker.submit(os.getpid).result() == os.getpid()
