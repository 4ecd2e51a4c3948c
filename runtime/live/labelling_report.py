"""What a camera source's labeller did over a take, for ``live --stats`` and the
``triangulate`` summary: frames labelled, ghosts, and the merged blobs (`capture.merges`)
named per marker."""

from __future__ import annotations

from collections import Counter

__all__ = ["LabellingTally"]


class LabellingTally:
    """Counts over the frames of a camera source (`add` each frame's
    `capture.stereo_pipeline.FrameStats`), summarised by `report`."""

    def __init__(self, names):
        self.names = tuple(names)
        self.frames = self.tracking = self.ghosts = self.labelled = 0
        self.withheld, self.hidden = Counter(), Counter()

    def add(self, stats) -> None:
        if stats is None:
            return
        self.frames += 1
        if stats.bootstrapping:
            return
        self.tracking += 1
        self.ghosts += stats.ghosts
        self.labelled += stats.labelled
        for assigned, hidden in stats.merged:
            self.withheld[self.names[assigned]] += 1
            self.hidden[self.names[hidden]] += 1

    def report(self) -> dict:
        """``{frames, tracking_frames, labelled_per_frame, ghosts_per_frame, merges,
        merged_withheld: {marker: frames}, merged_hidden: {marker: frames}}``: a merge's
        withheld marker had a merged blob's point and was left unlabelled, its hidden one is
        the marker the blob hid."""
        per = max(self.tracking, 1)
        return {"frames": self.frames, "tracking_frames": self.tracking,
                "labelled_per_frame": self.labelled / per, "ghosts_per_frame": self.ghosts / per,
                "merges": sum(self.withheld.values()),
                "merged_withheld": dict(self.withheld.most_common()),
                "merged_hidden": dict(self.hidden.most_common())}
