"""The panel: each browser's controls and folders, the shared readouts (status, session, refusals),
the plots and the weights, and the publisher that shows the loop's state in every browser.
May import: app.edge, app.input, app.loop, app.scene, app.monitor, hisar and viser."""
