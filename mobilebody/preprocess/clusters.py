"""Landmarks carried by rigid marker clusters (the CAST idea, Cappozzo et al. 1995).

Many labs put clusters on the thigh and shank and palpate the epicondyles and malleoli only in the static trial.
The static gives each landmark's position in its cluster's frame; in the walk the cluster's rigid motion (the
least-squares rotation of Kabsch/Umeyama, batched over frames) carries it back.  Landmarks the walk has are kept.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ..errors import MissingMarkersError
from ..trial import Trial

__all__ = ["rigid_fit", "carry_landmarks"]


def rigid_fit(template: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the rotation ``R`` (T, 3, 3) and translation ``t`` (T, 3) with ``observed ≈ R template + t`` in
    the least-squares sense, over the markers each frame has: ``template`` (K, 3), ``observed`` (T, K, 3) with NaN
    where a marker is missing; NaN in frames with fewer than three markers (a rotation needs three)."""
    present = np.isfinite(observed).all(axis=2)                                        # (T, K)
    weight = present.astype(float)
    count = weight.sum(axis=1)                                                         # (T,)
    safe = np.maximum(count, 1.0)[:, None]
    observed = np.where(present[..., None], observed, 0.0)
    template_centre = weight @ template / safe                                         # (T, 3)
    observed_centre = np.einsum("tk,tki->ti", weight, observed) / safe
    p = template[None] - template_centre[:, None]                                      # (T, K, 3)
    q = observed - observed_centre[:, None]
    covariance = np.einsum("tk,tki,tkj->tij", weight, q, p)                           # Σ w q pᵀ
    u, _, vt = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= sign[:, None]
    rotation = u @ vt
    rotation[count < 3] = np.nan
    translation = observed_centre - np.einsum("tij,tj->ti", rotation, template_centre)
    return rotation, translation


def carry_landmarks(walk: Trial, walk_raw: Trial, static: Trial, static_raw: Trial, clusters: Sequence) -> Trial:
    """``walk`` with each cluster's landmarks filled in where the walk lacks them (all frames or some).

    ``walk``/``static`` are the trials under our names (:func:`mobilebody.io.marker_maps.map_markers`),
    ``walk_raw``/``static_raw`` under the file's labels, which the clusters name."""
    labels, markers = list(walk.labels), walk.markers
    columns = {}
    for cluster in clusters:
        missing = [n for n in cluster.markers if n not in static_raw.labels or n not in walk_raw.labels]
        if missing:
            raise MissingMarkersError(walk.source, missing, purpose=f"the {cluster.name} cluster",
                                      available=walk_raw.labels)
        with np.errstate(invalid="ignore"):
            template = np.nanmean(static_raw.marker_set(cluster.markers), axis=0)          # (K, 3)
        rotation, translation = rigid_fit(template, walk_raw.marker_set(cluster.markers))
        for landmark in cluster.carries:
            if landmark not in static.labels:
                continue
            with np.errstate(invalid="ignore"):
                local = np.nanmean(static.markers[:, static.labels.index(landmark)], axis=0)
            if not np.isfinite(local).all():
                continue
            carried = np.einsum("tij,j->ti", rotation, local) + translation
            current = walk.markers[:, labels.index(landmark)] if landmark in labels else np.full_like(carried, np.nan)
            columns[landmark] = np.where(np.isfinite(current).all(axis=1)[:, None], current, carried)
    for landmark, values in columns.items():
        if landmark in labels:
            markers = markers.copy() if markers is walk.markers else markers
            markers[:, labels.index(landmark)] = values
        else:
            labels.append(landmark)
            markers = np.concatenate([markers, values[:, None]], axis=1)
    return replace(walk, markers=markers, labels=tuple(labels))
