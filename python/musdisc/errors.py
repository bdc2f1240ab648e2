"""Typed errors of musdisc.

Every error says what is wrong, where (file, line, muscle, attachment, point) and how to fix it.
The numerical errors (:class:`FitError`, :class:`LinesError`, :class:`EffectError` and their
subclasses) are raised by the Rust core, which maps each variant of its error enums to one of
these classes; the input errors (:class:`InputError` and subclasses) are raised by the Python
readers. Errors raised from the core carry the fields of the Rust error as attributes (``side``,
``index``, ``needed``, ``got``, ...), so that callers need not parse messages.

Every warning musdisc issues is a :class:`MusdiscWarning`; the command line prints each on one
line and groups many of one kind.
"""

from __future__ import annotations


class MusdiscError(Exception):
    """Base of every error musdisc raises on purpose."""


class FitError(MusdiscError, ValueError):
    """An attachment area cannot be fitted as asked."""


class TooFewPointsError(FitError):
    """Fewer points than the asked shape needs (an empty or one-point cloud for a line)."""


class NonFiniteError(FitError):
    """A coordinate is NaN or infinite."""


class DuplicatePointsError(FitError):
    """Two points coincide."""


class CollinearPointsError(FitError):
    """Collinear points where a plane was asked for."""


class CoincidentPointsError(FitError):
    """All points coincide where an extended shape was asked for."""


class ImplausibleSizeError(FitError):
    """An attachment far too large for metres (probably millimetres)."""


class BadOrderError(FitError):
    """A polynomial order other than 1, 2 or 3."""


class RankDeficientError(FitError):
    """The least-squares problem of a fit is rank deficient."""


class LinesError(MusdiscError, ValueError):
    """Lines of action cannot be generated as asked."""


class InadmissibleLineCountError(LinesError):
    """A number of lines the sampling scheme does not admit (odd n for strips on a plane)."""


class ZeroLengthLineError(LinesError):
    """A line of action of zero length (origin and insertion coincide)."""


class BadPairingError(LinesError):
    """Sub-area pairing that refers to missing sub-areas, or bad bundle weights."""


class EffectError(MusdiscError, ValueError):
    """Generalised force vectors cannot be computed as asked."""


class ShapeMismatchError(EffectError):
    """An array of the wrong shape was passed to the core."""


class ParameterError(EffectError):
    """A parameter out of range (a negative force, a tolerance above 1)."""


class EmptySweepError(EffectError):
    """A density sweep with no admissible line count."""


class ModelError(MusdiscError, ValueError):
    """A kinematic model that cannot be built (unsupported joint axis, bad index, not a tree)."""


class InputError(MusdiscError):
    """A file or manifest cannot be used as given."""


class MissingFileError(InputError, FileNotFoundError):
    """A file named by the user or a manifest does not exist."""


class MalformedFileError(InputError):
    """A file exists but cannot be parsed; the message names the file and line or element."""


class UnknownNameError(InputError, KeyError):
    """A muscle, attachment, body or landmark name that the dataset does not have."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class UnrepresentedComponentError(InputError):
    """A model component that changes a result and that musdisc does not represent (a wrap
    object type, a constraint); the message names it and what it affects."""


class UnitsError(InputError):
    """Coordinates whose size is implausible for the declared units (a femur 400 m long)."""


class AttachmentError(InputError):
    """A numerical error raised for one attachment, with the muscle, attachment and file named."""


class TimeRangeError(InputError, ValueError):
    """Times outside the data, or an empty time window."""


class MusdiscWarning(UserWarning):
    """Base of every warning musdisc issues."""


class OpenSimWarning(MusdiscWarning):
    """A component of an OpenSim model that :func:`musdisc.io.osim.reader.read_osim` does not represent."""


class OsimWriterWarning(MusdiscWarning):
    """References to a replaced muscle were removed from a controller, probe or other component."""


class PoseRangeWarning(MusdiscWarning):
    """A pose puts a coordinate outside its range in the model."""


class FilterWarning(MusdiscWarning):
    """A filter setting OpenSim changes (a cut-off above half the sampling rate)."""


__all__ = [
    "AttachmentError",
    "BadOrderError",
    "BadPairingError",
    "CoincidentPointsError",
    "CollinearPointsError",
    "DuplicatePointsError",
    "EffectError",
    "EmptySweepError",
    "FilterWarning",
    "FitError",
    "ImplausibleSizeError",
    "InadmissibleLineCountError",
    "InputError",
    "LinesError",
    "MalformedFileError",
    "MissingFileError",
    "ModelError",
    "MusdiscError",
    "MusdiscWarning",
    "NonFiniteError",
    "OpenSimWarning",
    "OsimWriterWarning",
    "ParameterError",
    "PoseRangeWarning",
    "RankDeficientError",
    "ShapeMismatchError",
    "TimeRangeError",
    "TooFewPointsError",
    "UnitsError",
    "UnknownNameError",
    "UnrepresentedComponentError",
    "ZeroLengthLineError",
]
