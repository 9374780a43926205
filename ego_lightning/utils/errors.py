"""The one error a user can fix (a missing file, a wrong checkpoint, an unbuilt stage, a bad data file).

The entry points print it as ``error: ...`` and exit 2, without a traceback
(:func:`ego_lightning.utils.run.exit_on_user_error`).
Layers above subclass it (``data.errors.DataFormatError``, ``checkpoints.CheckpointError``) so that one ``except``
catches them all and each message names the file and the field.
"""

from __future__ import annotations


class UserError(RuntimeError):
    """An error a user can fix; its message says what to do."""
