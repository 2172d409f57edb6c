"""The project's error hierarchy: every bad input is reported with a ``PtpnetError`` subclass
whose message names the bad value and what was expected."""


class PtpnetError(Exception):
    """Base of every error ptpnet raises on purpose."""


class ConfigError(PtpnetError, ValueError):
    """A configuration value (YAML file, parameter, CLI flag) is missing or out of range."""


class GeometryError(PtpnetError, ValueError):
    """An array has the wrong shape, or holds NaN/inf or a non-rigid transform."""


class CameraError(PtpnetError, ValueError):
    """Intrinsics or an image do not fit the camera model."""


class MeshFormatError(PtpnetError, ValueError):
    """A mesh or point-cloud file is missing, truncated or malformed."""


class ShoeFormatError(PtpnetError, ValueError):
    """A shoe-model folder breaks the format of DESIGN.md (missing file, wrong units, absurd
    extent, bad goal)."""


class RenderError(PtpnetError, ValueError):
    """A scene cannot be rendered as asked (shoe outside the view, bad pose, bad size)."""


def describe_exception(exc: BaseException, limit: int = 200) -> str:
    """``exc`` as ``"TypeName: first line of its message"`` (at most ``limit`` characters of
    it), or just ``"TypeName"`` when the message is empty: for wrapping an exception raised by
    a library (zipfile, zlib, the unpickler) into a one-line ``PtpnetError`` message."""
    lines = str(exc).strip().splitlines()
    name = type(exc).__name__
    return f"{name}: {lines[0][:limit]}" if lines else name
