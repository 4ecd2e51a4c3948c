"""Real markers and their calibration: the CMU C3D takes held out and gap-filled, markers
worn off the marker set."""
