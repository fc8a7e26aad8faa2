"""Verdicts: one :class:`Check` per compared quantity, grouped in a :class:`TestResult` per
qualification test, gathered in a :class:`QualificationReport`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Check", "TestResult", "QualificationReport"]


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


@dataclass(frozen=True)
class Check:
    """One quantity against its reference: pass if ``|measured - reference| <= tolerance``.

    Values are in display units (``unit``: N, mm, s, mm/s, % of the initial
    displacement, or a count). A non-finite measurement (the quantity could not be
    measured, e.g. no zero crossing) fails.

    Attributes
    ----------
    name:
        ``<test>.<case>.<quantity>``, e.g. ``control_dynamics.d0.1.+25%.first_zero_crossing``.
    measured, reference, tolerance:
        Values in ``unit``; ``tolerance`` is the half-width of the allowed band.
    unit:
        Display unit.
    detail:
        How the figure was obtained / which tolerance rule applies.
    """

    name: str
    measured: float
    reference: float
    tolerance: float
    unit: str
    detail: str = ""

    @property
    def test(self) -> str:
        return self.name.split(".", 1)[0]

    @property
    def deviation(self) -> float:
        return self.measured - self.reference

    @property
    def margin(self) -> float:
        """Tolerance minus the deviation magnitude, in ``unit`` (>= 0 passes)."""
        return self.tolerance - abs(self.deviation)

    @property
    def margin_fraction(self) -> float:
        """Margin as a fraction of the tolerance (1 = exact match, 0 = on the limit)."""
        return self.margin / self.tolerance if self.tolerance > 0 else math.nan

    @property
    def passed(self) -> bool:
        m = self.margin
        return bool(math.isfinite(m) and m >= 0.0)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "test": self.test,
            "passed": self.passed,
            "measured": _finite(self.measured),
            "reference": _finite(self.reference),
            "tolerance": _finite(self.tolerance),
            "margin": _finite(self.margin),
            "margin_fraction": _finite(self.margin_fraction),
            "unit": self.unit,
            "detail": self.detail,
        }


@dataclass
class TestResult:
    """All checks of one qualification test, with data for its plot."""

    name: str
    checks: list[Check]
    notes: list[str] = field(default_factory=list)
    plot_data: dict[str, Any] = field(default_factory=dict)

    __test__ = False  # not a pytest class

    @property
    def passed(self) -> bool:
        return bool(self.checks) and all(c.passed for c in self.checks)

    @property
    def worst(self) -> Check | None:
        """The check with the smallest margin fraction (non-finite first)."""
        if not self.checks:
            return None
        return min(
            self.checks, key=lambda c: c.margin_fraction if math.isfinite(c.margin_fraction) else -math.inf
        )

    def as_dict(self) -> dict[str, Any]:
        w = self.worst
        return {
            "name": self.name,
            "passed": self.passed,
            "n_checks": len(self.checks),
            "worst_check": w.name if w else None,
            "worst_margin_fraction": _finite(w.margin_fraction) if w else None,
            "notes": list(self.notes),
        }


@dataclass
class QualificationReport:
    """The results of a qualification run, how it was configured (``config``: options,
    tolerances, reference) and its provenance (``header``: date, tool version, the unit
    under test, the spec; :func:`~.provenance.report_header`)."""

    results: list[TestResult]
    config: dict[str, Any]
    header: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return bool(self.results) and all(r.passed for r in self.results)

    @property
    def checks(self) -> list[Check]:
        return [c for r in self.results for c in r.checks]

    def result(self, name: str) -> TestResult:
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(f"no test {name!r}; have {[r.name for r in self.results]}")

    @property
    def worst(self) -> Check | None:
        """The check with the smallest margin fraction (non-finite first)."""
        cs = self.checks
        if not cs:
            return None
        return min(cs, key=lambda c: c.margin_fraction if math.isfinite(c.margin_fraction) else -math.inf)

    @property
    def failing(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]

    @property
    def worst_margin_fraction(self) -> float:
        vals = [c.margin_fraction for c in self.checks]
        return min((v if math.isfinite(v) else -math.inf) for v in vals) if vals else math.nan

    def as_dict(self) -> dict[str, Any]:
        """The ``--json`` object: the ``header`` (provenance), overall ``passed``, the worst
        check, a flat ``tests`` list of checks (``name``, ``passed``, ``measured``,
        ``reference``, ``tolerance``, ``margin``, ...), one summary per test in ``groups``,
        and the configuration. Non-finite numbers are ``None`` (JSON has no NaN)."""
        from .provenance import json_safe

        w = self.worst
        return json_safe(
            {
                "header": self.header,
                "passed": self.passed,
                "worst_check": w.name if w else None,
                "worst_margin_fraction": _finite(self.worst_margin_fraction),
                "tests": [c.as_dict() for c in self.checks],
                "groups": [r.as_dict() for r in self.results],
                "config": self.config,
            }
        )
