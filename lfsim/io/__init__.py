"""Light field and capture I/O."""

from .exr import read_image, read_lightfield, write_image, write_lightfield
from .capture import Capture

__all__ = ["read_image", "read_lightfield", "write_image", "write_lightfield", "Capture"]
