"""Search for the most accurate sub-network within a latency budget: encodings, accuracy predictor, evolution."""

from easnet_search.search.budget import parse_budget
from easnet_search.search.evolution import (
    AccuracyModel,
    Candidate,
    EvolutionConfig,
    LatencyModel,
    NoFeasibleArch,
    SearchResult,
    evolutionary_search,
    random_search,
)
from easnet_search.search.find import SubnetChoice, find_subnet
from easnet_search.search.predictor import AccuracyPredictor, PredictorReport

__all__ = [
    "AccuracyModel",
    "AccuracyPredictor",
    "Candidate",
    "EvolutionConfig",
    "LatencyModel",
    "NoFeasibleArch",
    "PredictorReport",
    "SearchResult",
    "SubnetChoice",
    "evolutionary_search",
    "find_subnet",
    "parse_budget",
    "random_search",
]
