"""Reading fidtrack's YAML files: one mapping per file, unknown keys refused by name.

Sweep configs (:mod:`fidtrack.vision.app.sweep`), scenario files (:mod:`fidtrack.vision.track.scenarios`), ROS camera_info
calibrations (:mod:`fidtrack.vision.io.calibration`) and board files (:mod:`fidtrack.vision.camera.calibration`) are all a
YAML mapping of known keys. :func:`read_mapping` reads one and :func:`check_keys` refuses a key it does
not know, with the nearest known key as a hint; each failure is one line of the caller's own error class
(so that the command maps it to its exit code). Like :mod:`fidtrack.vision.errors`, every part of the package may
import this module; it imports only ``yaml`` (when called) and :mod:`fidtrack.vision.errors`.
"""

from __future__ import annotations

import difflib
from pathlib import Path

from fidtrack.vision.errors import FidtrackError, UsageError


def read_mapping(path: str | Path, what: str, error: type[FidtrackError] = UsageError, hint: str = "",
                 empty_ok: bool = False) -> dict:
    """The mapping a YAML file holds.

    Parameters
    ----------
    path : the file.
    what : what the file is, for the messages ("sweep config", "board file", ...).
    error : the exception class raised (a :class:`~fidtrack.vision.errors.FidtrackError`).
    hint : appended to the message when the file cannot be read (how to make one, say).
    empty_ok : an empty file is an empty mapping (else it is refused as not a mapping).

    Raises ``error``: the file cannot be read, is not YAML, or does not hold a mapping.
    """
    import yaml

    p = Path(path)
    try:
        d = yaml.safe_load(p.read_text())
    except OSError as e:
        raise error(f"cannot read {what} {p}: {e.strerror or e}{hint}") from None
    except yaml.YAMLError as e:
        raise error(f"{what} {p} is not valid YAML: {str(e).splitlines()[0]}") from None
    if d is None and empty_ok:
        return {}
    if not isinstance(d, dict):
        raise error(f"{what} {p} must be a mapping of keys, got {type(d).__name__}")
    return d


def did_you_mean(key, known) -> str:
    """`` (did you mean 'x'?)`` for the known key nearest ``key``, or ``''``."""
    close = difflib.get_close_matches(str(key), [str(k) for k in known], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_keys(keys, known, where: str, error: type[FidtrackError] = UsageError, prefix: str = "") -> None:
    """Raise ``error`` naming the first of ``keys`` not in ``known``: ``"{where}: unknown key {prefix}'k' (did
    you mean ...?); known keys: ..."``."""
    for k in keys:
        if k not in known:
            raise error(f"{where}: unknown key {prefix}{k!r}{did_you_mean(k, known)}; "
                        f"known keys: {', '.join(map(str, known))}")
