"""Light field and capture I/O."""

from .exr import lightfield_files, lightfield_grid, read_image, read_lightfield, write_image, write_lightfield
from .capture import Capture
from ..errors import LfsimError
from ..lightfield import central_views

__all__ = ["read_image", "read_lightfield", "write_image", "write_lightfield", "Capture"]
from .importers import IMAGE_EXT, import_lightfield, detect_layout, srgb_to_linear, linear_to_srgb  # noqa: E402

__all__ += ["import_lightfield", "detect_layout", "srgb_to_linear", "linear_to_srgb"]


def check_view_folder(folder: str) -> None:
    """Refuse a folder read as views (``lfsim import``, ``info``, any light field argument) that
    holds no view image but EXR light fields: each of those is a light field already, to be given
    as the ``.exr`` file itself, not a view of one."""
    import os

    try:
        names = [f for f in os.listdir(folder) if not f.startswith(".")]
    except OSError:
        return   # the reader names what is wrong
    if any(os.path.splitext(f)[1].lower() in IMAGE_EXT for f in names):
        return
    found = lightfield_files(folder)
    if found:
        shown = ", ".join(found[:3]) + (" ..." if len(found) > 3 else "")
        raise LfsimError(f"{folder}: a folder of EXR light fields ({shown}), not of view images; give the .exr file "
                         f"itself (e.g. {os.path.join(folder, found[0])}), which lfsim reads as a light field")


__all__ += ["check_view_folder"]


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
        check_view_folder(path)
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
