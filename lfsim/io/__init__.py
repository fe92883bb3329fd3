"""Light field and capture I/O."""

from .exr import read_image, read_lightfield, write_image, write_lightfield
from .capture import Capture

__all__ = ["read_image", "read_lightfield", "write_image", "write_lightfield", "Capture"]
from .importers import import_lightfield, detect_layout, srgb_to_linear, linear_to_srgb  # noqa: E402

__all__ += ["import_lightfield", "detect_layout", "srgb_to_linear", "linear_to_srgb"]
