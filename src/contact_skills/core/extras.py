"""The one error for a feature whose optional dependency (a package extra) is not installed."""

__all__ = ["MissingExtra"]


class MissingExtra(ImportError):
    """An optional dependency of the asked-for feature is not installed; the message names the
    extra that installs it."""
