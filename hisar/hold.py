"""The hold protocol's times: how a person says "still moving", in one place.

Hold-to-move (``hisar.commands.Jog``) and a gizmo drag (``GizmoTarget``) live on a signal the input
renews while it is held: a hold message at a steady rate, then a release (a drag's ``"end"``). The
dead-man ends a motion whose signal stops arriving, well before the arm goes far: a lost
connection, a closed tab or a window that lost focus stop the arm by themselves.

A press is a click until it is held: its first hold message is one small step (a hold and a release
at once), and motion goes on only from a later repeat (``*_CLICK_REPEATS``), so a click released
late by a busy page still moves one step. The browser's controls (app/input/), the scripts
(hisar.script) and the teleoperator's dead-man (hisar.teleop.TeleopLimits) all read these.

Plain data: seconds, hertz and counts. Nothing here imports anything.
"""

from __future__ import annotations

# -- the dead-man, in the control loop (TeleopLimits' defaults) ----------------------------------
HOLD_TIMEOUT_S = 0.4  # s without a hold message before a jog stops
DRAG_TIMEOUT_S = 0.6  # s without a gizmo update before a drag stops

# -- how often each input renews its hold --------------------------------------------------------
BUTTON_HOLD_HZ = 10.0  # a jog button's hold messages (viser's on_hold; the page caps GUI messages at ~20 Hz)
DEVICE_HOLD_HZ = 20.0  # a gamepad's or a 3D mouse's hold while deflected (it sends no events while held)
DRAG_UPDATE_HZ = 30.0  # a gizmo drag's updates, as a page sends them while the pointer moves

# -- a press that is a click until it is held ----------------------------------------------------
BUTTON_CLICK_REPEATS = 2  # a button's press moves on only from this repeat of its hold (200 ms pressed)
BUTTON_PRESS_GAP_S = 0.4  # a button's holds this far apart belong to two presses (the first's release was lost)
KEY_CLICK_REPEATS = 1  # a key's first keydown is its click; its auto-repeats are the hold

# -- a key, whose release nobody tells the server (viser sends keydowns and their repeats only) -----
KEY_REPEAT_DELAY_S = 0.7  # s a first keydown waits for its first repeat (systems default to 250-660 ms)
KEY_UP_S = 0.2  # s without a repeat: the key is up (repeats come every 30-40 ms; well inside the dead-man)

# -- telling a person that a hold was lost -------------------------------------------------------
LOST_GRACE_S = 1.0  # a lost hold is told only if the page sends no hold or release for this long after
HOLD_ECHO_S = 0.1  # the dead-man's word reaches the server's publisher at most this late (a frame, the pipe)
