"""Aircraft kinematics: frames (Eqs. 10, 11, 21-23), the 9-state kinematic model
(Eqs. 12-18) and a kinematically exact flight-test data simulator (Sec. IV)."""

from smoothid.aircraft.frames import G, body_rates, body_to_earth, earth_to_body, euler_rates
from smoothid.aircraft.kinematic import (
    BASE_OUTPUTS,
    INPUT_CHANNELS,
    RADAR_SUFFIXES,
    STATE_NAMES,
    channel_names_for_radars,
    corrected_inputs,
    input_parameter_names,
    kinematic_model,
    output_unit_kind,
)
from smoothid.aircraft.simulate import (
    DEFAULT_NOISE,
    DEFAULT_RADARS,
    TABLE1_ERRORS,
    SimulatedFlight,
    WindAxisManoeuvre,
    north_crossing_case,
    simulate_flight,
    vsra_case,
)

__all__ = [
    "G", "body_rates", "body_to_earth", "earth_to_body", "euler_rates",
    "BASE_OUTPUTS", "INPUT_CHANNELS", "RADAR_SUFFIXES", "STATE_NAMES",
    "channel_names_for_radars", "corrected_inputs", "input_parameter_names",
    "kinematic_model", "output_unit_kind",
    "DEFAULT_NOISE", "DEFAULT_RADARS", "TABLE1_ERRORS", "SimulatedFlight",
    "WindAxisManoeuvre", "north_crossing_case", "simulate_flight", "vsra_case",
]
