"""The 3D scene: the operating room and the patient, each browser's arm and live markers, the meshes,
the port and second instrument views, the view decorations and the camera pin.
May import: hisar and viser; no other room of app."""
