"""Failure codes and error types.

Structural mistakes (unknown law, missing parameter, malformed rows) raise
``ValueError`` at trace time. Failures that depend on values (a stop condition never
met, step-size collapse, leaving the law's domain) are result codes carried by the
trajectory, one per stage, so ``simulate`` stays pure under ``jit``/``vmap``;
:func:`granjax.check` turns them into a :class:`SimulationError` that names the stage,
the time and the state reached and keeps the partial trajectory.
"""

from __future__ import annotations

import enum


class Status(enum.IntEnum):
    """The outcome of one stage (``Trajectory.status``), of a sweep run, of a fitted test.

    The same codes are reported everywhere: the ``simulate`` summary and
    :class:`SimulationError` (``.status``), ``fit.json`` (``status`` per test, by name),
    a sweep's ``runs.csv`` (code) and ``summary.json`` (name: count). ``Status(code).message``
    says what happened and what to do.
    """

    OK = 0
    T_MAX = 1
    MAX_STEPS = 2
    SOLVER_FAILURE = 3
    LEFT_DOMAIN = 4
    ALREADY_MET = 5
    SKIPPED = 6
    NO_ZONE = 8
    MAX_SWITCHES = 10

    @property
    def message(self) -> str:
        return MESSAGES[int(self)]

    @classmethod
    def describe(cls, code) -> str:
        """``NAME: message`` of a code (unknown codes say so)."""
        try:
            s = cls(int(code))
        except ValueError:
            return f"unknown status {int(code)}"
        return f"{s.name}: {s.message}"


OK = Status.OK.value
T_MAX = Status.T_MAX.value
MAX_STEPS = Status.MAX_STEPS.value
SOLVER_FAILURE = Status.SOLVER_FAILURE.value
LEFT_DOMAIN = Status.LEFT_DOMAIN.value
ALREADY_MET = Status.ALREADY_MET.value
SKIPPED = Status.SKIPPED.value
NO_ZONE = Status.NO_ZONE.value
MAX_SWITCHES = Status.MAX_SWITCHES.value
# Internal markers between the phases of one stage; never in a returned status.
_BIFURCATED = 7  # a phase ended at the undrained bifurcation (the characteristic phase follows)
_SWITCHED = 9  # a phase ended at a law switch (e.g. elastic -> plastic; the next phase follows)

MESSAGES = {
    OK: "stop condition met",
    T_MAX: "the stop condition was not met before t_max; raise t_max or check the direction of the rate",
    MAX_STEPS: "the solver took max_steps steps without meeting the stop condition; raise max_steps",
    SOLVER_FAILURE: "step-size collapse or non-finite increments: the mixed system became singular "
    "(e.g. zero stiffness under stress control, or the undrained bifurcation with no branch rule)",
    LEFT_DOMAIN: "the state left the law's domain",
    ALREADY_MET: "the stop condition already holds at the start of the stage",
    SKIPPED: "not run: an earlier stage failed",
    MAX_SWITCHES: "the state crossed more zone switches (e.g. yield surfaces) in one stage than the law "
    "allows (law.max_switches); split the stage",
    NO_ZONE: "no zone of the law admits an increment along these rows (e.g. a stress-controlled "
    "path beyond the peak, where only softening under strain control could continue)",
}


class SimulationError(RuntimeError):
    """A run failed; ``.trajectory`` holds what was computed up to the failure."""

    def __init__(self, message, trajectory=None, stage=None, status=None):
        super().__init__(message)
        self.trajectory = trajectory
        self.stage = stage
        self.status = status


class ConfigError(ValueError):
    """A bad program, config or data file: the message names the field and the value."""
