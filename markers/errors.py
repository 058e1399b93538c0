"""The package's one exception hierarchy.

It lives in ``markers`` because ``markers`` depends on nothing else of ours;
``vision`` and ``render`` re-export and extend it. The CLI maps every
:class:`FidtrackError` to a one-line message and its ``exit_code``.
"""

from __future__ import annotations


class FidtrackError(Exception):
    """Base class of every error fidtrack raises on purpose."""

    #: exit status the CLI uses for this error
    exit_code = 1


class UsageError(FidtrackError):
    """Bad arguments or a bad input file given by the user (CLI exit 2)."""

    exit_code = 2


class SpecError(UsageError, ValueError):
    """A structure spec, marker family or other specification is invalid."""


class FamilyError(SpecError):
    """Unknown or unsupported marker family name."""
