"""Face tracks: the point model against interpolation and per-frame fits."""
