"""Device descriptions (data) and their forward models.

`get_device(name_or_path)` returns a built-in device or loads a user's TOML/JSON file;
`load_forward(device)` returns its shipped forward model (see `forward.ForwardModel`).
"""

from .base import Actuator, Device
from .forward import ForwardModel

__all__ = ["Actuator", "Device", "ForwardModel"]
