"""Reading flight data and configuration into canonical channels, SI units, one time grid.

Public API::

    load_config(path | None) -> Config
    read_record(source, config=None, format=None, t_from=None, t_to=None) -> FlightRecord
    parse_header("p [deg/s]") -> ("p", "deg/s");  si_factor(unit, channel, where) -> float

Channel names, units and kinds come from the catalogue, :mod:`smoothid.channels`.
"""

from smoothid.io.config import DEFAULT_ESTIMATE, ChannelMap, Config, config_from_dict, load_config
from smoothid.io.read import FORMATS, READERS, read_record
from smoothid.io.record import FlightRecord
from smoothid.io.units import STANDARD_GRAVITY, parse_header, si_factor, to_si, ureg

__all__ = [
    "DEFAULT_ESTIMATE",
    "ChannelMap",
    "Config",
    "config_from_dict",
    "load_config",
    "FORMATS",
    "READERS",
    "FlightRecord",
    "read_record",
    "STANDARD_GRAVITY",
    "parse_header",
    "si_factor",
    "to_si",
    "ureg",
]
