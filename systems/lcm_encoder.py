"""`SignalEncoder`: a vector input as the `lcmt_drake_signal` message of one LCM channel."""

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from systems.lcm_signal import CHANNELS, encode


class SignalEncoder(LeafSystem):
    """Encodes its input as the message of `channel` for an `LcmPublisherSystem`.

    Input port `value`: the channel's coordinates (`systems.lcm_signal.CHANNELS`, SI) in
    order, less `time_coordinate` if one is given.
    Output port `message` (abstract `SignalMessage`: `lcmt_drake_signal`, `timestamp` the context time in us;
    the `time_coordinate`, if any, holds the context time in s).
    No state, no events: the publisher's period decides when it is read.

    Args:
        channel: a key of `CHANNELS`.
        time_coordinate: a coordinate of the channel filled with the time of encoding (the
            time the message is sent), e.g. "sent_time_s".
    """

    def __init__(self, channel: str, time_coordinate: str = None):
        super().__init__()
        coords = CHANNELS[channel][1]
        self._channel = channel
        self._time_index = None if time_coordinate is None else coords.index(time_coordinate)
        n = len(coords) - (0 if time_coordinate is None else 1)
        self.set_name(f"encode_{channel}")
        self._value = self.DeclareVectorInputPort("value", n)
        self.DeclareAbstractOutputPort(
            "message", lambda: AbstractValue.Make(encode(channel, [0.0] * len(coords), 0.0)), self._calc_message,
            prerequisites_of_calc={self.time_ticket(), self._value.ticket()})

    def _calc_message(self, context, output):
        values = self._value.Eval(context).tolist()
        if self._time_index is not None:
            values.insert(self._time_index, context.get_time())
        output.set_value(encode(self._channel, values, context.get_time()))
