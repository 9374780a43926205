"""Errors for bad on-disk data, and the ``skip_bad`` policy that turns per-item errors into a counted warning."""

from __future__ import annotations

import logging
from os import PathLike

from ego_lightning.utils.errors import UserError

log = logging.getLogger(__name__)


class DataFormatError(UserError, ValueError):
    """A file that does not follow its format. The message names the file and the field or row.

    A :class:`~ego_lightning.utils.errors.UserError` (the entry points print it without a traceback) and, as
    before, a ``ValueError``.
    """

    def __init__(self, path: str | PathLike, problem: str, field: str | None = None):
        self.path = str(path)
        self.field = field
        where = f"{self.path}" + (f" [{field}]" if field else "")
        super().__init__(f"{where}: {problem}")


class BadItems:
    """Collects per-item errors. With ``skip_bad`` they are counted and warned about; without it the first raises."""

    def __init__(self, skip_bad: bool, what: str):
        self.skip_bad = skip_bad
        self.what = what
        self.errors: list[DataFormatError] = []

    def add(self, err: DataFormatError) -> None:
        if not self.skip_bad:
            raise err
        self.errors.append(err)

    def report(self) -> None:
        if self.errors:
            log.warning(
                "skipped %d bad %s (skip_bad=true); first: %s", len(self.errors), self.what, self.errors[0]
            )
