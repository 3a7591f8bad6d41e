"""The panel: each browser's controls, the shared readouts (status, session), the plots and the
weights, and the publisher that shows the loop's state in every browser.
May import: every room below it (edge, input, loop, scene, monitor), hisar and viser."""
