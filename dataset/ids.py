"""Stable identifiers shared by every stage.

A *capture* is one object x orientation x repeat of a session: the static capture (an
eye-view and a hand-view still taken together) and the trial recorded right after. Its id
joins the labellers' rankings (made on the eye view) to the training images (hand view).
Components are restricted to letters, digits, ``_`` and single ``-`` so the ids are safe
as file names, URL parts and WebDataset keys (which must not contain dots).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

SEP = "--"
_COMPONENT = re.compile(r"^[A-Za-z0-9_]+(-[A-Za-z0-9_]+)*$")
VIEWS = ("eye", "hand")


def check_component(kind: str, value: str) -> str:
    value = str(value)
    if not _COMPONENT.match(value):
        raise ValueError(
            f"{kind} {value!r} may hold only letters, digits, '_' and single '-' "
            f"(no spaces, dots, slashes or '--'); e.g. 'mug_01' or 'h090_v000'"
        )
    return value


@dataclass(frozen=True)
class CaptureKey:
    session_id: str
    object_id: str
    orientation: str
    trial: int = 0

    def __post_init__(self) -> None:
        check_component("session_id", self.session_id)
        check_component("object_id", self.object_id)
        check_component("orientation", self.orientation)
        if int(self.trial) < 0:
            raise ValueError(f"trial index must be >= 0, got {self.trial}")

    @property
    def capture_id(self) -> str:
        return capture_id(self.session_id, self.object_id, self.orientation, self.trial)

    def image_id(self, view: str) -> str:
        return image_id(self.capture_id, view)

    @property
    def file_stem(self) -> str:
        """Trial file name inside ``<root>/<session_id>/`` (without ``.mcap``)."""
        return f"{self.object_id}{SEP}{self.orientation}{SEP}t{int(self.trial):03d}"


def capture_id(session_id: str, object_id: str, orientation: str, trial: int = 0) -> str:
    for kind, v in (("session_id", session_id), ("object_id", object_id), ("orientation", orientation)):
        check_component(kind, v)
    return f"{session_id}{SEP}{object_id}{SEP}{orientation}{SEP}t{int(trial):03d}"


def image_id(capture: str, view: str) -> str:
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
    return f"{capture}{SEP}{view}"


def parse_capture_id(cid: str) -> CaptureKey:
    parts = cid.split(SEP)
    if len(parts) != 4 or not parts[3].startswith("t") or not parts[3][1:].isdigit():
        raise ValueError(
            f"{cid!r} is not a capture id (expected SESSION--OBJECT--ORIENTATION--tNNN)"
        )
    return CaptureKey(parts[0], parts[1], parts[2], int(parts[3][1:]))


def split_image_id(iid: str) -> tuple[str, str]:
    """``image id -> (capture id, view)``."""
    cid, _, view = iid.rpartition(SEP)
    if view not in VIEWS or not cid:
        raise ValueError(f"{iid!r} is not an image id (expected CAPTURE_ID--eye or --hand)")
    return cid, view
