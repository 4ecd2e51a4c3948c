"""Each frame's pose once, in order, from a receding horizon with any lag."""

from __future__ import annotations

from collections import deque

from solver.pose import PoseFeatures


class AlignedOutput:
    """Each frame's pose once, in order, from a horizon with any ``lag``.

    With ``lag`` L the horizon's pose at frame t is frame t - L's (`RecedingHorizon.emitted_lag`
    frames before the newest); early in a take it depicts a frame already given out, and after
    the horizon resets, a frame later than the next one owed. `covered` takes each step's
    frame (any token: a marker frame, an index) and pose and returns the (frame, pose) pairs
    it newly covers: none while it depicts a frame already out, else every frame owed up to
    the one it depicts (any a reset skipped held at this pose). `finish` gives the take's last
    frames as the window holds them (`RecedingHorizon.trailing`). With L = 0 each frame comes
    out with its own pose as it is solved.
    """

    def __init__(self, horizon):
        self.horizon = horizon
        self._owed: deque = deque()              # frames stepped but not yet given out

    def covered(self, frame, pose: PoseFeatures) -> list[tuple[object, PoseFeatures]]:
        self._owed.append(frame)
        depicted = len(self._owed) - 1 - self.horizon.emitted_lag
        return [(self._owed.popleft(), pose) for _ in range(depicted + 1)]

    def finish(self) -> list[tuple[object, PoseFeatures]]:
        """The frames still owed (at most the lag's), with the window's last estimates."""
        trailing = self.horizon.trailing()
        out = list(zip(self._owed, trailing[len(trailing) - len(self._owed):]))
        self._owed.clear()
        return out
