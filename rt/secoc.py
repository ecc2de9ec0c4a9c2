"""SecOC-style authentication of the safety frames: truncated HMAC-SHA-256 with time freshness.

The E2E CRC and alive counter (``rt.e2e``) catch corruption, not an attacker: both are public. The
frames that move the belt or start a crash (ActuatorCmd, BeltEncoder, CrashSensor, ActuatorStatus,
PreCrash; the DBC marks them with the message attribute ``SecOC 1``) therefore carry an
authenticator after AUTOSAR SecOC (SWS SecureOnboardCommunication, R4.x), with the sizes of its
CAN profile 1 (8-bit truncated freshness, 24-bit truncated MAC) and HMAC-SHA-256, one of the MAC
algorithms SecOC permits (via the crypto stack's MAC job), in place of profile 1's AES-128-CMAC.

Secured frame, 12 bytes (CAN FD DLC 9)::

    bytes 0..7   the authentic PDU: E2E-protected data as in every frame (CRC byte 0, counter byte 1)
    byte  8      truncated freshness value: the 8 least significant bits of the full value
    bytes 9..11  truncated MAC: the first 3 bytes of the HMAC-SHA-256 tag

Data to authenticator (SecOC's DataID | AuthenticPDU | FreshnessValue, big-endian as SecOC has it)::

    data_id (2 bytes) | bytes 0..7 of the frame | full freshness value (8 bytes, unsigned)

Freshness. The full freshness value is the sender's core tick (100 us) when it builds the frame:
SecOC's time-based freshness, on the synchronised tick both nodes count (on a vehicle a CAN time
base, AUTOSAR StbM/CanTSyn; in the SIL the run's tick). The receiver rebuilds the full value from
the 8 bits as the latest tick at most ``FV_AHEAD_TICKS`` after its own with those low bits, and
accepts a frame only if

* the value lies at most ``ACCEPT_TICKS`` before its own tick (a frame held back and sent later,
  or one recorded before a restart, is stale), and
* it is later than the last accepted value of that frame ID (a frame sent twice is a replay), and
* the MAC matches (compared in constant time).

Re-synchronisation after a restart needs no handshake: a restarted receiver forgets its last
values (:meth:`Authenticator.reset`) and takes the next genuine frame, since genuine frames carry
the time base; a restarted sender resumes at the time base's tick, after every value it sent. A
sender sends one frame per ID per tick at most (the DBC's cycles are >= 2 ticks).

Cost. The key's inner and outer SHA-256 states of HMAC (RFC 2104: H(K ^ opad | H(K ^ ipad | m)),
keys up to the 64-byte block zero-padded) are computed once, at configure time; each MAC copies
the two states (``hashlib`` objects) and hashes 18 + 32 bytes: about 1 us in CPython (a quarter
less than copying an ``hmac`` object, which carries the same two states in one OpenSSL context),
a few temporary objects and no growth. Cheap checks (length, window, replay) run before the
MAC, so old or repeated frames cost no hash. Nothing here raises at run time: :meth:`verify` and
:meth:`sign` return a status.

Keys: 16 or 32 bytes, from a file of hex digits (:func:`load_key`). :data:`TEST_KEY` is a fixed,
published key for reproducible SIL runs and is insecure by definition. The key is never part of a
repr, a message or a log.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import struct

from rt.errors import InputError
from rt.files import read_bytes

#: bytes of a secured frame: 8 authentic bytes, 1 freshness byte, 3 MAC bytes
SECURED_LENGTH = 12
#: bytes of the authentic PDU (E2E-protected data)
AUTHENTIC_LENGTH = 8
FV_OFFSET = 8
MAC_OFFSET = 9
MAC_BYTES = 3  # sign and verify handle the three bytes one by one (no temporaries)
FV_TRUNC_BITS = 8
_FV_MASK = (1 << FV_TRUNC_BITS) - 1
#: how far (ticks) a sender's clock may run ahead of the receiver's: the two nodes' ticks are one
#: time base, read at slightly different moments
FV_AHEAD_TICKS = 2
#: [E] oldest accepted frame (ticks before the receiver's tick): 1 ms, about 5x the worst-case response
#: time of a secured frame (sim.design.can_timing), far below the 256-tick span of the truncated value
ACCEPT_TICKS = 10

#: the published test key (bytes 0x00..0x0f): reproducible SIL runs and logs; INSECURE
TEST_KEY = bytes(range(16))
KEY_LENGTHS = (16, 32)
MAX_KEY_FILE_BYTES = 4096

# --- verify / sign statuses (0 = accepted) ---
SECOC_OK = 0
#: wrong MAC: forged, corrupted or sent with another key
SECOC_MAC = 1
#: freshness value not later than the last accepted one of this frame ID
SECOC_REPLAY = 2
#: freshness value older than the acceptance window
SECOC_STALE = 3
#: payload not SECURED_LENGTH bytes long
SECOC_LENGTH = 4
#: frame ID not secured, or unusable buffers
SECOC_ERROR_ARGUMENT = 5
STATUS_NAMES = ("OK", "MAC", "REPLAY", "STALE", "LENGTH", "ERROR_ARGUMENT")
#: the reasons a node's summary counts rejected frames under: the statuses' names in lower case
REJECT_REASONS = tuple(n.lower() for n in STATUS_NAMES[SECOC_MAC:SECOC_LENGTH + 1])


def reject_reason(status: int) -> str:
    """The :data:`REJECT_REASONS` entry of a rejection status; ``ERROR_ARGUMENT`` (a buffer the
    verifier could not read) counts as ``length``: to the receiver both are a frame it cannot check."""
    return STATUS_NAMES[status].lower() if SECOC_MAC <= status <= SECOC_LENGTH else "length"

_BLOCK = 64  # SHA-256 block size (bytes)
_FV = struct.Struct(">Q")
#: the authentic PDU as one 64-bit word: copied into the MAC input through an int, not a slice (a
#: memoryview slice is a ~200-byte temporary; the word is one small int and a 1-tuple)
_PDU = struct.Struct("<Q")
_CAUGHT = (TypeError, ValueError, IndexError, OverflowError, AttributeError, KeyError, struct.error)


def parse_key(text: str, where: str) -> bytes:
    """Key bytes from hex text (whitespace and one ``0x`` prefix allowed); the message never holds the key.

    Raises
    ------
    InputError
        Not hex, or not 16 or 32 bytes.
    """
    digits = re.sub(r"\s+", "", text)
    if digits[:2] in ("0x", "0X"):
        digits = digits[2:]
    if not digits or re.fullmatch(r"[0-9a-fA-F]+", digits) is None or len(digits) % 2:
        raise InputError(f"{where}: not a key: expected 32 or 64 hex digits")
    key = bytes.fromhex(digits)
    if len(key) not in KEY_LENGTHS:
        raise InputError(f"{where}: a {len(key)}-byte key; SecOC here takes 16 or 32 bytes")
    return key


def load_key(path) -> bytes:
    """The key in ``path`` (hex text, 16 or 32 bytes). Raises ``InputError`` with one line."""
    data = read_bytes(path, "key file", MAX_KEY_FILE_BYTES)
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise InputError(f"key file {path}: not a key: expected 32 or 64 hex digits") from None
    return parse_key(text, f"key file {path}")


def mac_input(data_id: int, authentic: bytes, fv: int) -> bytes:
    """Data to authenticator of one frame (module docstring); for tests and tools, not the step."""
    return int(data_id).to_bytes(2, "big") + bytes(authentic[:AUTHENTIC_LENGTH]) + _FV.pack(fv)


class Authenticator:
    """Signs and verifies the secured frames of one node.

    Parameters
    ----------
    key : bytes
        16 or 32 bytes.
    data_ids : mapping of int to int
        Secured CAN ID -> its 16-bit data ID (the DBC's ``E2EDataId``).

    Attributes
    ----------
    insecure : bool
        True when the key is :data:`TEST_KEY`.
    """

    __slots__ = ("insecure", "_inner", "_outer", "_last", "_msg", "_ids")

    def __init__(self, key: bytes, data_ids) -> None:
        key = bytes(key)
        if len(key) not in KEY_LENGTHS:
            raise InputError(f"SecOC key: {len(key)} bytes; 16 or 32 needed")
        self.insecure = hmac.compare_digest(key, TEST_KEY)
        block = key.ljust(_BLOCK, b"\0")  # 16 or 32 bytes: shorter than SHA-256's block, padded
        self._inner = hashlib.sha256(bytes(b ^ 0x36 for b in block))
        self._outer = hashlib.sha256(bytes(b ^ 0x5C for b in block))
        self._ids = {}
        self._last = {}
        self._msg = {}
        for fid, did in dict(data_ids).items():
            fid, did = int(fid), int(did)
            if not 0 <= did <= 0xFFFF:
                raise InputError(f"SecOC: data ID {did} of frame 0x{fid:X} is not 16-bit")
            self._ids[fid] = did
            self._last[fid] = -1
            buf = bytearray(2 + AUTHENTIC_LENGTH + _FV.size)
            buf[0:2] = did.to_bytes(2, "big")
            self._msg[fid] = buf

    def __repr__(self) -> str:
        key = "TEST KEY (insecure)" if self.insecure else "key set"
        return f"Authenticator({len(self._ids)} frames, {key})"

    def secured(self, frame_id: int) -> bool:
        return frame_id in self._ids

    def reset(self) -> None:
        """Forget the last accepted freshness values (a power-up): the next genuine frame re-synchronises."""
        for fid in self._last:
            self._last[fid] = -1

    def last_fv(self, frame_id: int) -> int:
        """Last accepted full freshness value of ``frame_id`` (-1: none since reset)."""
        return self._last.get(frame_id, -1)

    def _tag(self, msg: bytearray) -> bytes:
        """HMAC-SHA-256 of ``msg`` from the precomputed states (sign and verify inline the same)."""
        i = self._inner.copy()
        i.update(msg)
        o = self._outer.copy()
        o.update(i.digest())
        return o.digest()

    def sign(self, frame_id: int, buf, tick: int) -> int:
        """Write freshness byte and MAC into ``buf[8:12]`` for a frame built at ``tick``.

        ``buf`` is a writable bytes-like object of at least 12 bytes whose first 8 bytes are the
        encoded (E2E-protected) frame. Returns ``SECOC_OK`` or ``SECOC_ERROR_ARGUMENT`` (unknown ID,
        negative tick, short buffer: nothing written).
        """
        try:
            msg = self._msg.get(frame_id)
            if msg is None or tick < 0 or len(buf) < SECURED_LENGTH:
                return SECOC_ERROR_ARGUMENT
            _FV.pack_into(msg, 10, tick)  # first: a tick beyond 64 bits fails before anything is written
            _PDU.pack_into(msg, 2, _PDU.unpack_from(buf, 0)[0])
            i = self._inner.copy()
            i.update(msg)
            o = self._outer.copy()
            o.update(i.digest())
            tag = o.digest()
            buf[FV_OFFSET] = tick & _FV_MASK
            buf[MAC_OFFSET] = tag[0]
            buf[MAC_OFFSET + 1] = tag[1]
            buf[MAC_OFFSET + 2] = tag[2]
            return SECOC_OK
        except _CAUGHT:
            return SECOC_ERROR_ARGUMENT

    def verify(self, frame_id: int, data, length: int, tick: int) -> int:
        """Check one received frame at the receiver's ``tick``; on ``SECOC_OK`` its value is remembered.

        Parameters
        ----------
        frame_id : int
            CAN ID; must be secured.
        data : bytes, bytearray or a 1-D uint8 buffer
            At least ``length`` bytes.
        length : int
            Received payload length (must be :data:`SECURED_LENGTH`).
        tick : int
            The receiver's core tick.

        Returns
        -------
        int
            A ``SECOC_*`` status; only ``SECOC_OK`` means the frame may be used.
        """
        try:
            msg = self._msg.get(frame_id)
            if msg is None:
                return SECOC_ERROR_ARGUMENT
            if length != SECURED_LENGTH or len(data) < SECURED_LENGTH:
                return SECOC_LENGTH
            ref = tick + FV_AHEAD_TICKS
            fv = ref - ((ref - data[FV_OFFSET]) & _FV_MASK)
            if fv < 0 or tick - fv > ACCEPT_TICKS:
                return SECOC_STALE
            if fv <= self._last[frame_id]:
                return SECOC_REPLAY
            _PDU.pack_into(msg, 2, _PDU.unpack_from(data, 0)[0])
            _FV.pack_into(msg, 10, fv)
            i = self._inner.copy()
            i.update(msg)
            o = self._outer.copy()
            o.update(i.digest())
            tag = o.digest()
            # constant time as hmac.compare_digest: all three bytes are compared, no early exit
            # (and no temporary bytes objects, which the allocation-bounded step counts)
            m = MAC_OFFSET
            if (tag[0] ^ data[m]) | (tag[1] ^ data[m + 1]) | (tag[2] ^ data[m + 2]):
                return SECOC_MAC
            self._last[frame_id] = fv
            return SECOC_OK
        except _CAUGHT:
            return SECOC_ERROR_ARGUMENT


def secured_data_ids(frames) -> dict[int, int]:
    """Secured CAN ID -> data ID, from frame tables in the form of ``rt._generated.frames.FRAMES``
    (a frame is secured when its table has ``secured`` true: the DBC's ``SecOC`` attribute)."""
    return {int(f["frame_id"]): int(f["e2e_data_id"]) for f in frames if f.get("secured")}
