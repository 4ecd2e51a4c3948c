"""The two-camera path: calibration, stereo images to labelled markers, labelling through merges."""
