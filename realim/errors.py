"""One exception family per kind of failure; the CLI turns any of them into one line and exit status 2."""

__all__ = [
    "ConvertError",
    "FormatError",
    "ModelError",
    "OutputExistsError",
    "ProtocolError",
    "RealimError",
    "SimError",
    "SubmissionError",
    "ViewerError",
]


class RealimError(Exception):
    """Base of every error realim reports to a user: the message is one line saying what, where and the fix."""


class FormatError(RealimError):
    """A canonical sequence or dataset on disk is missing, malformed or inconsistent."""


class ProtocolError(RealimError):
    """A protocol, split or window request is invalid."""


class SubmissionError(RealimError):
    """A prediction file or submission is malformed or does not match its protocol."""


class ConvertError(RealimError):
    """A raw recording (bag, MCAP, rtabmap database, rig profile) cannot be converted."""


class SimError(RealimError):
    """The simulator was asked for something it cannot make."""


class OutputExistsError(RealimError):
    """An output path exists already; realim never overwrites."""


class ModelError(RealimError):
    """A model configuration or checkpoint is invalid, or does not fit the data it is used on."""


class ViewerError(RealimError):
    """The viewer was asked for something it cannot show or export."""
