"""A clean, non-editable install behaves like a library: ``pip install .`` into a
fresh virtual environment, then ``granjax`` from another directory runs the demo, writes
only into its output folder, and importing granjax leaves matplotlib's backend alone.

The fresh environment reuses the test environment's dependencies (a ``.pth`` line to its
site-packages, so the wheel's granjax comes first) and installs granjax itself with
``--no-deps``: what is tested is the wheel, not a second download of jax."""

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tree(folder):
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if "__pycache__" not in p.parts}


@pytest.mark.slow
def test_wheel_install_runs_the_demo_and_writes_only_its_output(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the test environment's packages, after the new site-packages (the editable granjax's
    # finder is a .pth file there, which a plain path line does not run)
    (site / "zz_test_env.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    build = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(build), str(ROOT)],
                   check=True, cwd=tmp_path)
    wheel = next(build.glob("granjax-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", str(wheel)],
                   check=True, cwd=tmp_path)
    # the tests' shared compilation cache and XLA setting (tests/conftest.py, the cache
    # outside both folders checked below): the wheel's programs are the checkout's, compiled
    # as this process compiles, so the demo reads what the in-process demo test compiled,
    # or leaves it for that test
    env = dict(os.environ)
    env.pop("MPLBACKEND", None)
    env.pop("PYTHONPATH", None)
    where = subprocess.run([str(py), "-c", "import granjax, matplotlib; matplotlib.use('svg'); "
                            "import granjax._plot; print(granjax.__file__); print(matplotlib.get_backend()); "
                            "print(granjax.__version__)"],
                           capture_output=True, text=True, check=True, cwd=tmp_path, env=env).stdout.split()
    assert Path(where[0]).is_relative_to(site), where  # the wheel's granjax, not the checkout
    assert where[1] == "svg"  # importing granjax left the host's backend alone
    assert where[2] != "0+unknown"
    assert (site / "granjax" / "_demo" / "demo_drained.csv").is_file()  # the demo data ship in the wheel
    before = _tree(site)
    work = tmp_path / "elsewhere"
    work.mkdir()
    run = subprocess.run([str(venv / "bin" / "granjax"), "-o", "report"], capture_output=True, text=True,
                         cwd=work, env=env, timeout=900)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert _tree(site) == before  # nothing written next to the code
    assert not (site / "calibration").exists()
    assert {p.split("/")[0] for p in _tree(work)} == {"report"}
    assert (work / "report" / "fit.json").is_file()
