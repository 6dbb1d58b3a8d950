"""Vectors as `lcmt_drake_signal` messages: the codec of the follower's LCM channels.

One message type for every channel (Drake ships it: `drake.lcmt_drake_signal`, fields `dim`,
`val[dim]`, `coord[dim]`, `timestamp`): named values, so a channel is self-describing on the
wire (`lcm-spy` shows the names) and a reader can check it got what it expects. The channels
and their coordinates are `CHANNELS`; the README's table is made from it.

Pure functions (`encode`, `decode`); the Drake blocks that call them are
`systems.lcm_encoder.SignalEncoder` and `systems.lcm_decoder.SignalDecoder`.
"""

import math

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


def encode(channel: str, values, time_s: float) -> lcmt_drake_signal:
    """The message of `channel` holding `values` (in CHANNELS order), stamped `time_s`
    (`timestamp` in microseconds)."""
    coords = CHANNELS[channel][1]
    values = [float(v) for v in values]
    if len(values) != len(coords):
        raise ValueError(f"{channel} holds {len(coords)} values, got {len(values)}")
    message = lcmt_drake_signal()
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
