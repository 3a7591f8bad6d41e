"""The scope monitor: the image through the laparoscope, rendered on the server (or by the page),
its overlay, the feed that shares it between browsers, and each browser's monitor window.
May import: app.scene (the meshes it draws), app.edge (the latency stamps of its pictures), hisar and viser."""
