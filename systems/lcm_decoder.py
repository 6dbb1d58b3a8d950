"""`SignalDecoder`: the `lcmt_drake_signal` message of one LCM channel as a vector output."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from systems.lcm_signal import CHANNELS, SignalMessage, decode


class SignalDecoder(LeafSystem):
    """Decodes the message an `LcmSubscriberSystem` holds for `channel`.

    Input port `message` (abstract `systems.lcm_signal.SignalMessage`: `lcmt_drake_signal`).
    Output port `value` (n = the channel's coordinates, SI): the message's values, or
    `default` while nothing (or a malformed message) has been received.
    No state, no events; the output is recomputed only when the message changes.

    Args:
        channel: a key of `systems.lcm_signal.CHANNELS`.
        default: the n values before the first good message.
    """

    def __init__(self, channel: str, default):
        super().__init__()
        self._channel = channel
        self._default = np.array(default, dtype=float)
        n = len(CHANNELS[channel][1])
        if self._default.shape != (n,):
            raise ValueError(f"{channel}: default needs {n} values")
        self.set_name(f"decode_{channel}")
        self._message = self.DeclareAbstractInputPort("message", AbstractValue.Make(SignalMessage()))
        self.DeclareVectorOutputPort("value", n, self._calc_value, prerequisites_of_calc={self._message.ticket()})

    def _calc_value(self, context, output):
        output.SetFromVector(decode(self._channel, self._message.Eval(context), self._default))
