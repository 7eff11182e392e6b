"""Accuracy bounds for your own test suites.

>>> from ssrtruth.testing import Bound, assert_bounds        # doctest: +SKIP
>>> assert_bounds(report, [Bound("correct_share_of_visible", minimum=0.9),
...                        Bound("recovered.ssr+pccm.escaped", minimum=0.5)], method="screen")

The report or metrics may be a :class:`~ssrtruth.metrics.Report` or
:class:`~ssrtruth.metrics.MethodMetrics`, or their ``to_dict()`` (what
``report.json`` holds). Metric names are dotted paths into a method's
metrics (``report.json``'s ``methods.<method>``), e.g. ``wrong_share``,
``shares.category.offscreen``, ``shares.outcome.none``,
``confusion.visible.correct``, ``confusion.visible.none: budget``,
``reflection_error.ssr+cm.category.escaped.mae``,
``reflection_error.oracle.cells.visible.correct.mae``,
``reflection_error.ssr.category.visible.display_mae``,
``noise_floor.category.visible``, ``composite.ssr+pccm.flip``. Names with
spaces and colons are written as they are; only dots separate the parts.
"""

from __future__ import annotations

from dataclasses import dataclass

from .metrics import MethodMetrics, Report

__all__ = ["Bound", "metric_value", "check_bounds", "assert_bounds"]


@dataclass(frozen=True)
class Bound:
    """``minimum <= metric <= maximum`` (either side optional); ``why`` says
    where the numbers come from and is repeated in failure messages."""

    metric: str
    minimum: float | None = None
    maximum: float | None = None
    why: str = ""

    def __post_init__(self):
        if self.minimum is None and self.maximum is None:
            raise ValueError(f"Bound {self.metric!r}: give a minimum, a maximum or both")


def metric_value(metrics: MethodMetrics | dict, path: str):
    """The value at a dotted ``path`` of a method's metrics (KeyError naming the missing part)."""
    value = _as_dict(metrics)
    for part in path.split("."):
        if not isinstance(value, dict) or part not in value:
            raise KeyError(f"metric {path!r}: no {part!r} (have {', '.join(value) if isinstance(value, dict) else '-'})")
        value = value[part]
    return value


def _as_dict(value):
    return value.to_dict() if isinstance(value, (Report, MethodMetrics)) else value


def _metrics_of(report_or_metrics: Report | MethodMetrics | dict, method: str | None) -> dict:
    report_or_metrics = _as_dict(report_or_metrics)
    if "methods" in report_or_metrics:
        methods = report_or_metrics["methods"]
        if method is None:
            if len(methods) != 1:
                raise ValueError(f"the report has methods {', '.join(methods)}: pass method=")
            method = next(iter(methods))
        return methods[method]
    return report_or_metrics


def check_bounds(report_or_metrics: Report | MethodMetrics | dict, bounds, *, method: str | None = None) -> list[str]:
    """One explanation per violated bound (empty when all hold)."""
    metrics = _metrics_of(report_or_metrics, method)
    failures = []
    for bound in bounds:
        try:
            value = metric_value(metrics, bound.metric)
        except KeyError as exc:
            failures.append(str(exc.args[0]))
            continue
        why = f" ({bound.why})" if bound.why else ""
        if value is None:
            failures.append(f"{bound.metric} is undefined (no pixels of that kind){why}")
        elif bound.minimum is not None and value < bound.minimum:
            failures.append(f"{bound.metric} = {value:.4g} is below the minimum {bound.minimum:.4g}{why}")
        elif bound.maximum is not None and value > bound.maximum:
            failures.append(f"{bound.metric} = {value:.4g} is above the maximum {bound.maximum:.4g}{why}")
    return failures


def assert_bounds(report_or_metrics: Report | MethodMetrics | dict, bounds, *, method: str | None = None) -> None:
    """Raise ``AssertionError`` listing every violated bound with its value."""
    failures = check_bounds(report_or_metrics, bounds, method=method)
    if failures:
        label = f" for method {method}" if method else ""
        raise AssertionError(f"{len(failures)} accuracy bound(s) violated{label}:\n  " + "\n  ".join(failures))
