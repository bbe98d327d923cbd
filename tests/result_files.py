"""Result files edited as a user or a bug could edit them, their checksum sealed again."""

from __future__ import annotations

import json
import os

import torch

from torchdrcpi._result_file import _checksum


def tampered(path: str | os.PathLike, out: str | os.PathLike, change) -> str | os.PathLike:
    """Write ``path``'s result to ``out`` after ``change(meta)`` edits its metadata in place,
    with a checksum that matches again (so only the field checks can refuse it)."""
    payload = torch.load(path, weights_only=True)
    meta = json.loads(payload["meta"])
    change(meta)
    payload["meta"] = json.dumps(meta)
    payload["checksum"] = _checksum(payload["meta"], payload["tensors"], payload["policies"])
    torch.save(payload, out)
    return out
