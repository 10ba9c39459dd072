"""The kinds of lab test a calibration reads, fits and scores, in one table.

Each kind says what drives the test (its *control*: the model is compared with the data
at the control's measured values), which quantities a test of that kind is scored on
(residuals, R², the report's panels) and which columns a data file of that kind must
hold. Everything else (the readers, the residuals, the report, the recipes' weights)
reads this table.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class KindSpec:
    """One kind of lab test.

    Attributes:
        name: ``drained``, ``undrained`` or ``oedometric``.
        control: the driving variable, at whose measured values the model is compared.
        compared: the quantities a test of this kind is scored on.
        needed: the columns a data file of this kind must hold.
    """

    name: str
    control: str
    compared: tuple[str, ...]
    needed: tuple[str, ...]


TEST_KINDS: dict[str, KindSpec] = {k.name: k for k in (
    KindSpec("drained", control="eps1", compared=("q", "epsv"), needed=("eps1", "epsv", "q", "p")),
    KindSpec("undrained", control="eps1", compared=("q", "p"), needed=("eps1", "q", "p")),
    KindSpec("oedometric", control="sig1", compared=("e",), needed=("sig1", "eps1")),
)}
KINDS = tuple(TEST_KINDS)
#: what each kind is scored on, by kind
COMPARED = {name: k.compared for name, k in TEST_KINDS.items()}
#: every quantity some kind is scored on, in table order
COMPARED_QUANTITIES = tuple(dict.fromkeys(q for k in TEST_KINDS.values() for q in k.compared))
#: compared quantities scaled by their largest |value| (the others by their range)
STRESS_LIKE = frozenset({"q", "p", "sig1", "sig3"})

#: kPa. Where the modelled and scored part of an oedometer curve starts (the same rule for
#: fitting, prediction and scores; ``_labdata.seat``): oedometer records start at
#: sigma1 = 0 with a bedding phase (on KFS, 40 % of the first loading's change of void
#: ratio happens below 10 kPa), which no law of a homogeneous element describes. The
#: simulation starts where the first loading reaches this stress, from the void ratio
#: measured there, with sigma3 = sigma1/2; the points below it are not scored.
OEDOMETER_SEATING_STRESS = 10.0


def table_entries(table):
    """``(law, role, kind, quantity, stats)`` for every entry of a cross-kind table."""
    for law, by_role in table.items():
        for role, by_kind in by_role.items():
            for kind, by_q in by_kind.items():
                for q, d in by_q.items():
                    yield law, role, kind, q, d
