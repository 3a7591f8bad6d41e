"""The control loop: teleoperator, controller, plant and estimator at a fixed rate, its process, its
shared signals, its rings and statistics, and the typed snapshot it sends the server.
May import: hisar only; no viser and no other room of app (it runs in a process of its own)."""
