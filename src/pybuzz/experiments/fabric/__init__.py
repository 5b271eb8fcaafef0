"""Decentralised collaborative transport of a fabric by micro-UAVs:
controller tuning (:mod:`.tuning`)."""
from .tuning import (DistanceRateEstimator, FormationTuning, damping_ratios, tune_critical,
                     tune_for_payload)

__all__ = ["DistanceRateEstimator", "FormationTuning", "damping_ratios", "tune_critical",
           "tune_for_payload"]
