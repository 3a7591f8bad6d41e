"""The edge: who may say what. The message gate (each browser message judged before viser runs it),
control ownership (one browser drives, the others watch) and the watchdog on the control loop.
May import: hisar and viser; no other room of app (the input and panel rooms ask the edge)."""
