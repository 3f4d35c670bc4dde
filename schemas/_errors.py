"""Errors of the wire.

Exception tree::

    SchemaError                  any message, program or key that does not validate
    ├── ProtocolVersionError     a peer speaks another major protocol version
    └── ProgramSyntaxError       a program text or token array that is not a valid program
    TransportError               zenoh failed underneath (session, query, declaration)
"""

from __future__ import annotations

__all__ = ["ProgramSyntaxError", "ProtocolVersionError", "SchemaError", "TransportError"]


class SchemaError(ValueError):
    """A message or program that does not validate; ``reason`` says what and how to fix it."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class ProtocolVersionError(SchemaError):
    """The message was written by a peer of another major protocol version."""


class ProgramSyntaxError(SchemaError):
    """A bad program; ``position`` is the character offset (text) or token index (tokens)."""

    def __init__(self, reason: str, position: int) -> None:
        super().__init__(f"at position {position}: {reason}")
        self.position = position


class TransportError(RuntimeError):
    """zenoh failed underneath; the message names the endpoint or key involved."""
