"""A real keyboard layout and real key presses on an X display (``setxkbmap`` and ``xdotool``):
what a participant's keyboard sends a browser, hardware key codes and all, rather than the
events a WebDriver makes up. Xvfb resets the layout, so use it on an ``Xvnc`` display
(:func:`kermitbot.harness.engines.x_display`)."""

from __future__ import annotations

import os
import subprocess


class XKeyboard:
    def __init__(self, display: str) -> None:
        self.env = {**os.environ, "DISPLAY": display}

    def _run(self, *args: str) -> str:
        done = subprocess.run(args, env=self.env, capture_output=True, text=True, check=True)
        return done.stdout

    def set_layout(self, layout: str) -> None:
        """The display's keyboard layout, as ``setxkbmap`` names it (``de``, ``fr``, ``us``)."""
        self._run("setxkbmap", layout)
        assert f"layout:     {layout}" in self._run("setxkbmap", "-query")

    def click(self, x: int, y: int) -> None:
        """A mouse click at screen pixel (x, y): the window under it takes the keyboard, as it
        would from a participant's click."""
        self._run("xdotool", "mousemove", str(x), str(y), "click", "1")

    def press(self, *keysyms: str, delay_ms: int = 120) -> None:
        """Each key typed as the layout types it: an X keysym (``minus``, ``slash``, ``y``),
        with modifiers as ``ctrl+f``; ``slash`` on a German layout is Shift+7."""
        self._run("xdotool", "key", "--delay", str(delay_ms), *keysyms)
