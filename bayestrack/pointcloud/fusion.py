"""Fusing the detections of overlapping cameras (all in the world frame)."""
from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from bayestrack.pointcloud.detection import PersonDetection

__all__ = ["fuse_detections"]


def fuse_detections(detections: list[PersonDetection], radius: float = 0.4
                    ) -> list[PersonDetection]:
    """Merge detections of the same person seen by several cameras.

    Greedy, best score first: every not yet merged detection from *another* camera
    within ``radius`` metres of the best remaining one joins it (one camera never
    sees the same person twice, so its own detections stay apart).  A fused
    detection has the score-weighted mean position, the covariance of the
    information-weighted combination when every member has one, the largest surface
    in view of any member (a person is seen when one camera sees enough of them) and
    the score, height, camera, pixels and depths of its best member.  Output is sorted by score.

    Parameters
    ----------
    detections : list of PersonDetection
        Every camera's detections of one frame.
    radius : float, optional
        Largest distance of a merge, metres.

    Returns
    -------
    list of PersonDetection
        The fused detections.
    """
    if not detections:
        return []
    order = sorted(range(len(detections)), key=lambda i: -detections[i].score)
    xy = np.array([detections[i].xy for i in order], dtype=np.float64).reshape(-1, 2)
    cams = [detections[i].camera for i in order]
    used = np.zeros(len(order), dtype=bool)
    out = []
    for a in range(len(order)):
        if used[a]:
            continue
        group = [a]
        used[a] = True
        taken = {cams[a]}
        near = np.nonzero(~used & (np.linalg.norm(xy - xy[a], axis=1) <= radius))[0]
        for b in near[np.argsort(np.linalg.norm(xy[near] - xy[a], axis=1))]:
            if cams[b] not in taken:
                group.append(b)
                taken.add(cams[b])
                used[b] = True
        best = detections[order[a]]
        if len(group) == 1:
            out.append(best)
            continue
        members = [detections[order[g]] for g in group]
        w = np.array([max(m.score, 1e-9) for m in members])
        pos = (w[:, None] * xy[group]).sum(axis=0) / w.sum()
        cov = None
        if all(m.cov is not None for m in members):
            info = sum(np.linalg.inv(m.cov) for m in members)
            cov = np.linalg.inv(info)
        areas = [m.area for m in members if m.area is not None]
        # the crown is seen when some camera sees it
        out.append(replace(best, xy=pos, cov=cov, area=max(areas) if areas else None,
                           crown_cut=all(m.crown_cut for m in members)))
    return out
