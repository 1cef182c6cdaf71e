"""The dbc package's exceptions: one root, messages that name the message, signal and value."""


class DbcError(Exception):
    """Root of the wire contract's errors."""


class ContractError(DbcError):
    """A DBC file is missing, malformed, or lacks what the contract requires (E2E attributes...)."""


class EncodeError(DbcError):
    """A message cannot be encoded: a signal is missing, unknown, or out of range."""
