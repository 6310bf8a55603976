"""The paper's comparison as a benchmark: methods run on identical instances with identical metrics."""

from .harness import run_benchmark, summarize
from .methods import METHODS

__all__ = ["METHODS", "run_benchmark", "summarize"]
