"""The simulated RC input: the radio's channels, a ground station's overrides, the mode switch (pure).

As ArduPilot's RC_Channels (libraries/RC_Channel) keeps them:

* 16 channels (NUM_RC_CHANNELS). The simulated radio holds its sticks still: every
  channel at its trim, 1500 us, but throttle (channel 3) at the bottom, 1000 us, as in
  ArduPilot's own SITL without a joystick.
* RC_CHANNELS_OVERRIDE (GCS_MAVLINK::handle_rc_channels_override): channels 1-8 take
  any value but UINT16_MAX (no change), and 0 releases the channel back to the radio;
  channels 9-16 ignore 0 and UINT16_MAX and release on UINT16_MAX - 1. An override
  lasts RC_OVERRIDE_TIME after it was last set (RC_Channel::has_override): a negative
  time never runs out, 0 disables overrides, so a ground station must keep sending.
* The flight-mode switch (RC_Channel::read_mode_switch): the channel FLTMODE_CH
  (ArduPlane's default 8; 0 here: none) falls in one of six PWM bands (< 1231, < 1361,
  < 1491, < 1621, < 1750, above), outside 900-2200 it is ignored; a new band counts once
  it has held :data:`MODE_SWITCH_DEBOUNCE_S`, and only a change of band changes the
  mode (to FLTMODE1..6 of that band). The radio's own position at start changes nothing:
  the vehicle starts in its configured mode.

Times are vehicle seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

CHANNELS = 16
"""RC channels kept (ArduPilot NUM_RC_CHANNELS)."""
NO_CHANGE = 0xFFFF
"""UINT16_MAX in an override: leave the channel as it is."""
RELEASE_HIGH = 0xFFFE
"""UINT16_MAX - 1 on channels 9-16: release back to the radio."""
TRIM_US = 1500
THROTTLE_LOW_US = 1000
THROTTLE_CHANNEL = 3
MODE_SWITCH_DEBOUNCE_S = 0.2
"""MODE_SWITCH_DEBOUNCE_TIME_MS."""
MODE_BANDS_US = (1231, 1361, 1491, 1621, 1750)
"""Upper (exclusive) PWM of mode-switch positions 0-4; position 5 is above."""
VALID_US = (900, 2200)
"""A mode-switch pulse at or outside these is an error and ignored."""


def radio_defaults() -> tuple[int, ...]:
    """The simulated radio's channels, us (module docstring)."""
    return tuple(THROTTLE_LOW_US if ch == THROTTLE_CHANNEL else TRIM_US for ch in range(1, CHANNELS + 1))


def mode_switch_position(pwm_us: int) -> int | None:
    """The flight-mode switch position (0-5) of a pulse, or None if it is not a valid one."""
    if pwm_us <= VALID_US[0] or pwm_us >= VALID_US[1]:
        return None
    return next((i for i, top in enumerate(MODE_BANDS_US) if pwm_us < top), len(MODE_BANDS_US))


@dataclass(slots=True)
class _Override:
    value_us: int
    time_s: float


class RcInput:
    """The channels as the autopilot reads them: the radio's, or a live override."""

    def __init__(self, radio_us: Sequence[int] | None = None) -> None:
        self.radio_us = tuple(radio_us) if radio_us is not None else radio_defaults()
        self._overrides: list[_Override | None] = [None] * CHANNELS
        self._switch_channel = 0
        """The channel the mode switch was last read on (0: not yet)."""
        self._switch_last: int | None = None
        """The mode-switch position last acted on (or the radio's, latched at the first read)."""
        self._switch_seen: int | None = None
        self._switch_since_s = 0.0

    def override(self, values_us: Sequence[int], t: float) -> None:
        """An RC_CHANNELS_OVERRIDE's chan1_raw.. (up to 18; 17 and 18 are beyond the 16 kept)."""
        for i, value in enumerate(values_us[:CHANNELS]):
            if i < 8:
                if value == NO_CHANGE:
                    continue
                self._overrides[i] = None if value == 0 else _Override(int(value), t)
            elif value not in (0, NO_CHANGE):
                self._overrides[i] = None if value == RELEASE_HIGH else _Override(int(value), t)

    def _live(self, i: int, t: float, timeout_s: float) -> _Override | None:
        o = self._overrides[i]
        if o is None or timeout_s == 0:
            return None
        return o if timeout_s < 0 or t - o.time_s < timeout_s else None

    def values(self, t: float, timeout_s: float) -> tuple[int, ...]:
        """Each channel's pulse at ``t``, us, with overrides that last ``timeout_s`` (RC_OVERRIDE_TIME)."""
        return tuple(o.value_us if (o := self._live(i, t, timeout_s)) is not None else self.radio_us[i]
                     for i in range(CHANNELS))

    def overridden(self, t: float, timeout_s: float) -> int:
        """How many channels a live override holds."""
        return sum(self._live(i, t, timeout_s) is not None for i in range(CHANNELS))

    def mode_switch(self, channel: int, t: float, timeout_s: float) -> int | None:
        """Read the flight-mode switch on ``channel`` (1-16; 0: none) at ``t``: the new
        position to change mode to, once a new band has held the debounce time; else None."""
        if not 1 <= channel <= CHANNELS:
            return None
        if channel != self._switch_channel:  # at start (or a new FLTMODE_CH): the radio's switch is where it is
            self._switch_channel = channel
            self._switch_last = self._switch_seen = mode_switch_position(self.radio_us[channel - 1])
        position = mode_switch_position(self.values(t, timeout_s)[channel - 1])
        if position is None:
            return None
        if position == self._switch_last:
            return None
        if position != self._switch_seen:
            self._switch_seen, self._switch_since_s = position, t
            return None
        if t - self._switch_since_s < MODE_SWITCH_DEBOUNCE_S - 1e-9:
            return None
        self._switch_last = position  # acted on even if the mode change fails, as ArduPilot does
        return position
