"""The wire contract: the .dbc files and the thinnest code around them.

``dbc.load("classic" | "fd")`` gives a validated :class:`Contract`; its ``encoder()`` fills
E2E counters and CRCs by message name, its ``checker()`` checks received frames. Nothing here
knows the emulator, the DUT shim or the bench.
"""

from dbc.codec import Check, Checker, Encoder, Status, USABLE
from dbc.contract import LAYOUTS, SAMPLE_COUNTER, Contract, MessageSpec, SignalSpec, dbc_path, load, load_file
from dbc.errors import ContractError, DbcError, EncodeError

__all__ = [
    "Check", "Checker", "Contract", "ContractError", "DbcError", "Encoder", "EncodeError", "LAYOUTS",
    "MessageSpec", "SAMPLE_COUNTER", "SignalSpec", "Status", "USABLE", "dbc_path", "load", "load_file",
]
