"""Reading flight data and configuration into canonical channels, SI units, one time grid.

Public API::

    load_config(path | None) -> Config
    read_record(source, config=None, format=None, t_from=None, t_to=None) -> FlightRecord
    parse_header("p [deg/s]") -> ("p", "deg/s");  si_factor(unit, channel, where) -> float
"""

from smoothid.io.channels import CANONICAL, INPUTS, OUTPUTS, known_channels, radar_channels, si_unit
from smoothid.io.config import DEFAULT_ESTIMATE, ChannelMap, Config, config_from_dict, load_config
from smoothid.io.record import FlightRecord, read_record
from smoothid.io.units import STANDARD_GRAVITY, parse_header, si_factor, to_si, ureg

__all__ = [
    "CANONICAL",
    "INPUTS",
    "OUTPUTS",
    "known_channels",
    "radar_channels",
    "si_unit",
    "DEFAULT_ESTIMATE",
    "ChannelMap",
    "Config",
    "config_from_dict",
    "load_config",
    "FlightRecord",
    "read_record",
    "STANDARD_GRAVITY",
    "parse_header",
    "si_factor",
    "to_si",
    "ureg",
]
