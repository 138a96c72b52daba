"""Analysis of a run: the step response, the card table, uncertainties and verdicts.

``stats`` works on plain arrays; ``regions`` fits the planes of a step; ``run`` turns a run's
journal into ``results.csv`` and ``analysis.json``.
"""

from inspection.analysis.stats import (
    ALPHA,
    K_COVERAGE,
    UNCERTAINTY_STATEMENT,
    card_table,
    card_values,
    evaluate,
    match_planes,
    step_response,
    sweep_values,
)

__all__ = [
    "ALPHA", "K_COVERAGE", "UNCERTAINTY_STATEMENT", "card_table", "card_values", "evaluate",
    "match_planes", "step_response", "sweep_values",
]
