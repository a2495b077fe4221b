"""Warn once per predicted bound-crossing episode (OURS).

A controller that predicts the crossing of a bound it cannot hold (``safe_sodo_sat``:
``bound_warning() -> (channel, seconds ahead) | None``, refreshed every control tick) says so at
the control rate; the ground should hear it once per episode, as a STATUSTEXT of severity
WARNING, not 250 times a second. An episode starts with the first prediction and ends once no
prediction has been made for ``clear_s`` of simulated time (so a prediction that flickers near
its threshold stays one episode); a prediction for another channel during an episode is a new
episode of that channel. Pure: time is the caller's (simulated) clock.
"""

from __future__ import annotations


class CrossingWarner:
    """The episode state machine; ``update`` returns the warning text to send, or None."""

    def __init__(self, clear_s: float = 1.0):
        if not clear_s > 0.0:
            raise ValueError(f"clear_s must be > 0, got {clear_s!r}")
        self.clear_s = clear_s
        self.channel: str | None = None  # the episode's channel, None between episodes
        self._last_seen_s = 0.0
        self.episodes = 0

    def update(self, t_s: float, prediction: tuple[str, float] | None) -> str | None:
        if prediction is None:
            if self.channel is not None and t_s - self._last_seen_s >= self.clear_s:
                self.channel = None
            return None
        channel, ahead_s = prediction
        self._last_seen_s = t_s
        if channel == self.channel:
            return None
        self.channel = channel
        self.episodes += 1
        return (f"bound crossing predicted: {channel} in {ahead_s:.1f} s "
                f"(at t = {t_s + ahead_s:.1f} s)")
