"""Light field and capture I/O."""

from .exr import read_image, read_lightfield, write_image, write_lightfield
from .capture import Capture
from ..errors import LfsimError

__all__ = ["read_image", "read_lightfield", "write_image", "write_lightfield", "Capture"]
from .importers import import_lightfield, detect_layout, srgb_to_linear, linear_to_srgb  # noqa: E402

__all__ += ["import_lightfield", "detect_layout", "srgb_to_linear", "linear_to_srgb"]


def load_lightfield(path, views: int | None = None, scale: float | None = None, **import_options):
    """A :class:`~lfsim.lightfield.LightField` from an EXR file or any folder ``lfsim import`` reads;
    ``views`` keeps the central ``views x views`` views, ``scale`` resamples every view (EXR
    light fields and folders alike);
    ``import_options`` (``fmt``, ``pattern``, ``grid``, ``index_base``, ``srgb``, ``progress``)
    go to :func:`~lfsim.io.importers.import_lightfield` for folders."""
    import os

    path = os.fspath(path)
    if os.path.isdir(path):
        return import_lightfield(path, views=views, scale=scale, **import_options)
    if not os.path.isfile(path):
        raise LfsimError(f"{path}: no such light field (EXR file or folder of views)")
    lf = read_lightfield(path)
    if views is not None and (lf.V, lf.U) != (views, views):
        lf = lf.crop_views(views)
    if scale is not None and scale != 1:
        lf = lf.resample(scale)
    return lf


__all__ += ["load_lightfield"]
