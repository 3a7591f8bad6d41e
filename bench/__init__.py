"""Benchmarks of the HISAR controller and demo server (not part of the test suite).

``python -m bench.run`` prints every figure beside its target and writes ``bench/results.json``.
Sections: ``cycle`` (control cycle breakdown), ``pink`` (against pink's ``solve_ik``), ``solvers``
(every installed qpsolvers backend), ``load`` (the real server at 1 kHz with raw websocket clients:
loop timing, gizmo latency, bandwidth) and ``soak`` (server memory over minutes).
"""
