"""A second process that draws some of a report's figures while this one draws the rest.

A report's figures are matplotlib work under Python's lock, one after the other: about
half of a warm ``granjax calibrate`` (3 s of the demo's 5 s, 7 s of the KFS recipe's
15 s), while the second core waits. :class:`FigureWorker` starts a Python process at
the start of a calibration job, so that its imports (granjax, matplotlib: about 2 s)
happen while the fit runs. The report then hands it one call (the per-kind test
figures, the largest) and draws the others here.

The worker is a plain ``python -m granjax.calibration._figure_worker`` reading pickled
calls on its standard input (not :mod:`multiprocessing`, whose ``spawn`` re-imports the
caller's main module). Whatever goes wrong there (no process, a broken pipe, an error in
the call, no answer within the timeout), the call is made here instead, so the report
is the same, and an error is raised from where it happens.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading

from .._runtime import Background


class FigureWorker:
    """A figure process, started now; a context manager (``close`` ends the process)."""

    def __init__(self, timeout=300.0):
        self.timeout = float(timeout)
        self._lock = threading.Lock()  # one call at a time on the pipes
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        except OSError:
            self._proc = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            proc.stdin.close()
            proc.wait(timeout=5)
        except Exception:  # noqa: BLE001 - a worker that does not stop is killed
            proc.kill()
            proc.wait()

    def submit(self, fn, *args) -> "_Call":
        """Start ``fn(*args)`` in the worker; :meth:`_Call.result` waits for its value
        (or computes it here, see the module's note)."""
        return _Call(self, fn, args)


class _Call:
    def __init__(self, worker, fn, args):
        self._fn, self._args, self._timeout = fn, args, worker.timeout
        self.ran_in_worker = None  # known once result() has returned
        self._exchange = None
        proc = worker._proc
        if proc is None or proc.poll() is not None:
            return
        try:
            payload = pickle.dumps((fn.__module__, fn.__qualname__, args), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # noqa: BLE001 - not picklable: done here
            return
        # written from a thread: a worker still importing reads nothing yet, and a payload
        # larger than the pipe's buffer would block this process until it does
        self._exchange = Background(_exchange, worker._lock, proc, payload)

    def result(self):
        """The call's value: the worker's, or (where it has none) the call's made here."""
        try:
            reply = self._exchange.result(self._timeout) if self._exchange is not None else None
        except Exception:  # noqa: BLE001 - a broken pipe, no reply in time: the call is made here
            reply = None
        self.reply = reply
        self.ran_in_worker = reply is not None and reply[0] == "ok"
        return reply[1] if self.ran_in_worker else self._fn(*self._args)


def _exchange(lock, proc, payload):
    """Send one call, read its reply ``("ok", value)`` or ``("error", repr)``."""
    with lock:
        proc.stdin.write(len(payload).to_bytes(8, "little") + payload)
        proc.stdin.flush()
        n = int.from_bytes(_read_exactly(proc.stdout, 8), "little")
        return pickle.loads(_read_exactly(proc.stdout, n))


def _read_exactly(stream, n):
    data = stream.read(n)
    if data is None or len(data) != n:
        raise EOFError("figure worker: no reply")
    return data


def _serve(stdin, stdout):
    import importlib

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401 - imported before the first call arrives

    while True:
        head = stdin.read(8)
        if len(head) < 8:
            return
        module, name, args = pickle.loads(_read_exactly(stdin, int.from_bytes(head, "little")))
        try:
            fn = importlib.import_module(module)
            for part in name.split("."):
                fn = getattr(fn, part)
            reply = ("ok", fn(*args))
        except BaseException as exc:  # noqa: BLE001 - reported; the caller draws it itself
            reply = ("error", repr(exc))
        data = pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL)
        stdout.write(len(data).to_bytes(8, "little") + data)
        stdout.flush()


if __name__ == "__main__":
    # the replies get the standard output's file; anything printed goes to stderr
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    _serve(sys.stdin.buffer, replies)
