"""Decentralised collaborative transport of a fabric by micro-UAVs, in emulation.

* :mod:`.tuning` -- ``k`` and ``B`` of the formation controllers from the payload;
* :mod:`.config` -- :class:`FlightConfig` (frozen) and :class:`FlightResult`,
  the weight-limit check;
* :mod:`.world` -- the physics world of a flight (bodies + fabric + air);
* :mod:`.flight` -- ``run_flight(config, seed)`` through the ground station;
* :mod:`.protocol` -- the study's 11 flights, table, plots and logs
  (``pybuzz experiment fabric``).
"""
from .config import (CONDITIONS, FlightConfig, FlightResult, PayloadTooHeavy, check_payload,
                     flight_seed)
from .flight import run_flight
from .protocol import ProtocolResult, protocol_flights, run_protocol, write_outputs
from .tuning import (DistanceRateEstimator, FormationTuning, damping_ratios, tune_critical,
                     tune_for_payload)

__all__ = ["DistanceRateEstimator", "FormationTuning", "damping_ratios", "tune_critical",
           "tune_for_payload", "CONDITIONS", "FlightConfig", "FlightResult", "PayloadTooHeavy",
           "check_payload", "flight_seed", "run_flight", "ProtocolResult", "protocol_flights",
           "run_protocol", "write_outputs"]
