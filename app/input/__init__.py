"""Input: every way a person moves the arm. The input seam, the press/hold/release of a held control,
one module per device (keys, jog buttons, gizmo drags, gamepad and 3D mouse) and their registry.
May import: app.edge, hisar and viser; never the loop, scene, monitor or panel rooms."""
