"""Errors that are the user's to fix: the CLI prints their message and exits non-zero."""


class PacpError(Exception):
    """Base class of every error caused by bad input (files, images, configs, scenarios)."""


class BitstreamError(PacpError):
    """A .pacp file is corrupt, truncated, foreign, or made by another model."""


class ImageError(PacpError):
    """An input image is missing, unreadable, or of a kind the codec does not handle."""


class ConfigError(PacpError):
    """A configuration file or option is invalid."""


class ValueOutOfRange(ConfigError, ValueError):
    """A value given to the codec that it cannot use (λ, a rate, a budget): a ValueError to a Python caller,
    a one-line error on the command line."""


class CheckpointError(PacpError):
    """A checkpoint is missing, unreadable, or not a pacp model."""
