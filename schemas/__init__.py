"""The wire: msgpack messages, key expressions, program text, protocol versions, validation."""

from ._errors import ProgramSyntaxError, ProtocolVersionError, SchemaError, TransportError
from ._messages import (
    MAX_BATCH,
    PRIMITIVE_SETS,
    Ack,
    ErrorReply,
    Job,
    JobBatch,
    JobRequest,
    Result,
    ResultBatch,
    Status,
)
from ._program import MAX_PROGRAM_DEPTH, MAX_PROGRAM_TOKENS, REACHING, PrimitiveSet, Program
from ._transport import (
    DEFAULT_ENDPOINT,
    DEFAULT_PREFIX,
    Keys,
    free_endpoint,
    open_session,
    zenoh_config,
)
from ._wire import MAX_MESSAGE_BYTES, PROTOCOL_VERSION, Fields, is_name, pack, unpack

__all__ = [
    "DEFAULT_ENDPOINT",
    "DEFAULT_PREFIX",
    "MAX_BATCH",
    "MAX_MESSAGE_BYTES",
    "MAX_PROGRAM_DEPTH",
    "MAX_PROGRAM_TOKENS",
    "PRIMITIVE_SETS",
    "PROTOCOL_VERSION",
    "REACHING",
    "Ack",
    "ErrorReply",
    "Fields",
    "Job",
    "JobBatch",
    "JobRequest",
    "Keys",
    "PrimitiveSet",
    "Program",
    "ProgramSyntaxError",
    "ProtocolVersionError",
    "Result",
    "ResultBatch",
    "SchemaError",
    "Status",
    "TransportError",
    "free_endpoint",
    "is_name",
    "open_session",
    "pack",
    "unpack",
    "zenoh_config",
]
