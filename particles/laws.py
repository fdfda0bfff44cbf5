"""The contact laws by name.

A law is chosen when the step is built: its registry code travels in the ``LawTable``
the kernels get, and the per-contact dispatch (``contact.contact_force``) branches on
it once per contact, a branch that always goes the same way.  Case validation reads
the same registry, so a case naming a law that is not here is refused with the list of
those that are.
"""
from __future__ import annotations

from dataclasses import dataclass

LINEAR = 0


@dataclass(frozen=True)
class ContactLaw:
    name: str
    code: int
    summary: str


LAWS = {
    "linear": ContactLaw(
        "linear", LINEAR,
        "linear spring-dashpot normal force with Coulomb-limited tangential spring (Cundall-Strack); "
        "the paper's law"),
}

#: the law of every built-in case (the paper's)
DEFAULT_LAW = "linear"


def law_named(name: str) -> ContactLaw:
    """The law registered as ``name``; a ValueError naming the known ones otherwise."""
    try:
        return LAWS[name]
    except (KeyError, TypeError):
        raise ValueError(f"contact law {name!r} is unknown; allowed: {', '.join(sorted(LAWS))}") from None
