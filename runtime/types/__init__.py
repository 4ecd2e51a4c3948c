"""The bottom of `runtime`, beside `runtime.formats`: the frame types every part passes around
(marker frames, solved poses, marker tracks, marker sets) and the TOML table reader. It
imports only `solver` (the layers: `pyproject.toml`'s import-linter contracts)."""
