"""Vectors as `lcmt_drake_signal` messages: the codec of the follower's LCM channels.

One message type for every channel (Drake ships it: `drake.lcmt_drake_signal`, fields `dim`,
`val[dim]`, `coord[dim]`, `timestamp`): named values, so a channel is self-describing on the
wire (`lcm-spy` shows the names) and a reader can check it got what it expects. The channels
and their coordinates are `CHANNELS`; the README's table is made from it.

Pure functions (`encode`, `decode`); the Drake blocks that call them are
`systems.lcm_encoder.SignalEncoder` and `systems.lcm_decoder.SignalDecoder`. In the blocks'
ports a message is a `SignalMessage`: `lcmt_drake_signal` on the wire, but immutable by
convention, so the copies Drake makes of abstract values (of the subscriber's state at every
update, of the encoder's output) are the object itself rather than a `copy.deepcopy` (about
80 us each: half of the follower's period over LCM went there).
"""

import math
import struct

import numpy as np
from drake import lcmt_drake_signal

# channel -> (direction, coordinates); every value SI (m, rad, s), W frame, headings continuous.
CHANNELS = {
    "PBDR_MEASUREMENT": ("world -> follower", (
        "waist_x_m", "waist_y_m", "waist_heading_rad", "left_foot_x_m", "left_foot_y_m",
        "right_foot_x_m", "right_foot_y_m", "valid", "sample_time_s")),
    "PBDR_BASE_STATE": ("world -> follower", (
        "x_m", "y_m", "theta_rad", "xdot_mps", "ydot_mps", "thetadot_radps", "measured_time_s")),
    "PBDR_COMMAND": ("follower -> world", (
        "u_x", "u_y", "u_theta", "measurement_time_s", "sent_time_s")),
}


# The type's fingerprint: the first 8 bytes of every encoded message.
_FINGERPRINT = lcmt_drake_signal().encode()[:8]


class SignalMessage(lcmt_drake_signal):
    """An `lcmt_drake_signal` that is never changed once made (`encode` and `decode` make
    them; nothing assigns to their fields afterwards), so copying one returns it. Its wire
    format is `lcmt_drake_signal`'s: any LCM tool reads it as that type."""

    __slots__ = ()

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    @staticmethod
    def decode(data: bytes) -> "SignalMessage":
        """The message of `data` (lcmt_drake_signal's fingerprint and encoding)."""
        if data[:8] != _FINGERPRINT:
            raise ValueError("Decode error: not an lcmt_drake_signal")
        message = SignalMessage()
        dim = struct.unpack_from(">i", data, 8)[0]
        message.dim = dim
        message.val = struct.unpack_from(f">{dim}d", data, 12)
        at, coords = 12 + 8 * dim, []
        for _ in range(dim):
            size = struct.unpack_from(">I", data, at)[0]
            coords.append(data[at + 4:at + 3 + size].decode("utf-8", "replace"))
            at += 4 + size
        message.coord = coords
        message.timestamp = struct.unpack_from(">q", data, at)[0]
        return message


def encode(channel: str, values, time_s: float) -> SignalMessage:
    """The message of `channel` holding `values` (in CHANNELS order), stamped `time_s`
    (`timestamp` in microseconds)."""
    coords = CHANNELS[channel][1]
    values = [float(v) for v in values]
    if len(values) != len(coords):
        raise ValueError(f"{channel} holds {len(coords)} values, got {len(values)}")
    message = SignalMessage()
    message.dim = len(coords)
    message.val = values
    message.coord = list(coords)
    message.timestamp = int(round(time_s * 1e6)) if math.isfinite(time_s) else 0
    return message


def decode(channel: str, message, default) -> np.ndarray:
    """The values of a `channel` message in CHANNELS order, or `default` when the message
    is empty (nothing received yet) or is not this channel's (wrong size or names): a
    malformed message never reaches a block."""
    coords = CHANNELS[channel][1]
    if message is None or message.dim != len(coords) or list(message.coord) != list(coords) \
            or len(message.val) != len(coords):
        return np.array(default, dtype=float)
    return np.array(message.val, dtype=float)
