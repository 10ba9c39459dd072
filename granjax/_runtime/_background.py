"""Work that runs beside the main thread: compilations that do not wait for each other.

XLA compiles a program without holding Python's lock, so two programs that do not
depend on each other (a fit's Jacobian and the evaluation that follows it, or the main
fit and a comparison law's) compile side by side on two cores. Tracing holds the lock,
so that part still takes turns. :class:`Background` runs one call in a daemon thread (an
interrupted command does not wait for it) and hands back its result, or raises its
error, where the result is wanted.
"""

from __future__ import annotations

import threading


class Background:
    """``fn(*args, **kwargs)`` started now in a daemon thread; :meth:`result` joins it."""

    def __init__(self, fn, *args, **kwargs):
        self._value = self._error = None

        def run():
            try:
                self._value = fn(*args, **kwargs)
            except BaseException as exc:  # noqa: BLE001 - re-raised by result()
                self._error = exc

        self._thread = threading.Thread(target=run, daemon=True, name=f"granjax-{getattr(fn, '__name__', 'work')}")
        self._thread.start()

    def result(self, timeout=None):
        """The call's value once it has finished; its exception, re-raised, if it failed;
        ``TimeoutError`` if it has not finished within ``timeout`` seconds (``None``: wait)."""
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError(f"{self._thread.name}: not finished within {timeout} s")
        if self._error is not None:
            raise self._error
        return self._value

    def wait(self) -> None:
        """Join, ignoring a failure (a warm-up whose error the caller's own call reports)."""
        self._thread.join()
