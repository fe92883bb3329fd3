"""Light field and capture I/O."""

from .exr import lightfield_grid, read_image, read_lightfield, write_image, write_lightfield
from .capture import Capture
from ..errors import LfsimError
from ..lightfield import central_views

__all__ = ["read_image", "read_lightfield", "write_image", "write_lightfield", "Capture"]
from .importers import import_lightfield, detect_layout, srgb_to_linear, linear_to_srgb  # noqa: E402

__all__ += ["import_lightfield", "detect_layout", "srgb_to_linear", "linear_to_srgb"]


def load_lightfield(path, views: int | None = None, scale: float | None = None, *, views_asked: str | None = None,
                   views_by: str | None = None, **import_options):
    """A :class:`~lfsim.lightfield.LightField` from an EXR file or any folder ``lfsim import`` reads;
    ``views`` keeps the central ``views x views`` views, ``scale`` resamples every view (EXR
    light fields and folders alike);
    ``import_options`` (``fmt``, ``pattern``, ``grid``, ``index_base``, ``srgb``, ``progress``)
    go to :func:`~lfsim.io.importers.import_lightfield` for folders.

    A grid without the central ``views x views`` views is refused before its pixels are read
    (:func:`~lfsim.lightfield.central_views`): ``views_asked`` names the option that asked for
    them when the user gave it (``"--views"``), ``views_by`` who reads them by default."""
    import os

    path = os.fspath(path)
    if os.path.isdir(path):
        return import_lightfield(path, views=views, scale=scale, views_asked=views_asked, views_by=views_by,
                                 **import_options)
    if not os.path.isfile(path):
        raise LfsimError(f"{path}: no such light field (EXR file or folder of views)")
    if views is not None:   # judged on the header's shape, before any pixel is decoded
        V, U = lightfield_grid(path)
        central_views(V, U, views, path, views_asked, views_by)
    lf = read_lightfield(path)
    if views is not None and (lf.V, lf.U) != (views, views):
        lf = lf.crop_views(views, path, views_asked, views_by)
    if scale is not None and scale != 1:
        lf = lf.resample(scale)
    return lf


__all__ += ["load_lightfield"]
