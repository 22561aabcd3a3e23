"""Search for the most accurate sub-network within a latency budget: encodings, accuracy predictor, evolution."""

from easnet_search.search.budget import NoFeasibleArch, check_budget, parse_budget
from easnet_search.search.evolution import EvolutionConfig, evolutionary_search, random_search
from easnet_search.search.find import SubnetChoice, choose_subnet, find_subnet
from easnet_search.search.predictor import AccuracyPredictor, PredictorReport
from easnet_search.search.scoring import AccuracyModel, Candidate, LatencyModel, SearchResult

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
    "check_budget",
    "choose_subnet",
    "evolutionary_search",
    "find_subnet",
    "parse_budget",
    "random_search",
]
