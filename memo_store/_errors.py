"""Errors of the memo store, its storage, its client and its roadmap.

Exception tree::

    MemoError                     anything the memo store or its client refuses
    ├── MemoRequestError          the store answered with an error reply (``code``, ``reason``)
    ├── StoreUnavailableError     no store answered in time (none running, or unreachable)
    ├── StorageError              the database cannot be opened, is locked or has another schema
    ├── JournalError              the client's journal cannot be read, written or locked
    ├── RegistryError             a robot registration names a bad space, robot or operator
    └── NoPathError               no chain of known-free configurations joins two configurations

Bad messages are :class:`schemas.SchemaError` (raised by the decoders); the service turns them
into error replies.
"""

from __future__ import annotations

__all__ = [
    "JournalError",
    "MemoError",
    "MemoRequestError",
    "NoPathError",
    "RegistryError",
    "StorageError",
    "StoreUnavailableError",
]


class MemoError(RuntimeError):
    """Base of every error raised by memo_store."""


class MemoRequestError(MemoError):
    """The store refused a request; ``code`` is the error reply's code, ``reason`` its text."""

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(f"memo store refused the request ({code}): {reason}")
        self.code = code
        self.reason = reason


class StoreUnavailableError(MemoError):
    """No memo store answered on the key expression within the timeout."""


class StorageError(MemoError):
    """The embedded database failed or does not belong to this version."""


class JournalError(MemoError):
    """The observation journal cannot be used."""


class RegistryError(MemoError):
    """A robot cannot be registered or unregistered as asked."""


class NoPathError(MemoError):
    """The memo knows no free path between two configurations."""
