"""Decentralised collaborative transport of a fabric by micro-UAVs, in emulation.

* :mod:`.tuning` -- the study's closed forms for ``k`` and ``B`` from the payload;
* :mod:`.loop` -- the formation loop as flown (velocity setpoints through the
  on-board controller) and the tuning critically damped for it (the default);
* :mod:`.config` -- :class:`FlightConfig` (frozen) and :class:`FlightResult`,
  the weight-limit check;
* :mod:`.world` -- the physics world of a flight (bodies + fabric + air);
* :mod:`.flight` -- ``run_flight(config, seed)`` through the ground station;
* :mod:`.protocol` -- the study's 11 flights, table, plots and logs
  (``pybuzz experiment fabric``);
* :mod:`.factorial` -- the controlled fabric x controller design
  (``--design factorial``);
* :mod:`.sensitivity` -- one factor at a time (``--design sensitivity``).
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
