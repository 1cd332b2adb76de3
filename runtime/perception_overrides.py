"""Perception's and matching's settings from the runtime config: ``perception.pipeline`` and
``perception.matching``, each key an optional override (null: perception's own value).

Perception derives its settings from the objects' and walls' heights
(``PerceptionConfig.for_object_height``); a key given here replaces the derived value, a key left
out keeps it. The keys are the fields of ``npmo.perception.pipeline.PerceptionConfig`` (the scalar
ones; the height map's and the plane fit's follow the heights) and of
``npmo.perception.matching.MatchConfig``; their defaults are documented there.
"""

from __future__ import annotations

import dataclasses

from pydantic import Field

from npmo.schema import Int, Schema


class _Overrides(Schema):
    def given(self) -> dict:
        """The keys set (not null)."""
        return {k: v for k, v in dict(self).items() if v is not None}

    def to_dict(self) -> dict:
        return self.given()


class PipelineOverrides(_Overrides):
    """Overrides of ``PerceptionConfig``'s scalar settings."""

    top_fraction: float | None = Field(None, gt=0, le=1, description="a cell is on top of something above this share "
                                       "of high points")
    min_top_points: Int | None = Field(None, ge=1, description="points for a cell's top")
    blob_min_area: float | None = Field(None, gt=0, description="cells: unexplained regions this big are reported as blobs")
    low_confidence: float | None = Field(None, ge=0, le=1, description="an estimate below this is reported as doubtful")
    plane_max_tilt_deg: float | None = Field(None, gt=0, le=90, description="degrees the fitted table may differ from "
                                             "the calibrated one")
    plane_max_offset_m: float | None = Field(None, gt=0, le=0.1, description="m the fitted table may lie off the calibrated one")
    edge_cells: float | None = Field(None, ge=0, le=5, description="cells the height map drops beside an edge")
    free_margin_m: float | None = Field(None, gt=0, le=0.1, description="m beyond a top's height a pixel saw no top "
                                        "(default: a quarter of the object height)")


class MatchingOverrides(_Overrides):
    """Overrides of ``MatchConfig`` (fitting objects to segments)."""

    area_tol_frac: float | None = Field(None, ge=0, description="a segment is a candidate for an object when their "
                                        "areas differ by at most area_tol_frac * area + area_tol_cells")
    area_tol_cells: float | None = Field(None, ge=0, description="cells")
    accept_frac: float | None = Field(None, ge=0, description="a one-object fit is accepted when its mismatch <= "
                                      "accept_frac * area + accept_cells")
    accept_cells: float | None = Field(None, ge=0, description="cells")
    unobserved_weight: float | None = Field(None, ge=0, le=1, description="share a body over unobserved cells costs")
    hidden_weight: float | None = Field(None, ge=0, le=1, description="the same where its top would be hidden")
    subset_frac: float | None = Field(None, ge=0, description="objects sharing a segment: their areas sum to its own "
                                      "within subset_frac * area + subset_cells")
    subset_cells: float | None = Field(None, ge=0, description="cells")
    subsets_tried: Int | None = Field(None, ge=1, description="object subsets tried per segment")
    joint_candidates: Int | None = Field(None, ge=1, description="per object in a shared segment, its best poses considered")
    joint_slack_cells: float | None = Field(None, ge=0, description="cells: poses this near its best change")
    joint_slack_frac: float | None = Field(None, ge=0, description="or this share of its area")
    joint_beam: Int | None = Field(None, ge=1, description="the joint fit's beam width")
    joint_rotations_per_cell: Int | None = Field(None, ge=1, description="rotations kept per cell")
    joint_anchor_candidates: Int | None = Field(None, ge=1, description="anchor poses tried")
    containment: float | None = Field(None, ge=0, le=1, description="inside a residual region: this share of the seen "
                                      "model must be explained")
    min_visible: float | None = Field(None, ge=0, le=1, description="and at least this share of the body seen")
    rotation_weight: float | None = Field(None, ge=0, description="cost per rotation bin away from the expected one")
    rotation_cap_bins: Int | None = Field(None, ge=0, description="rotation bins that cost is capped at")
    prior_weight: float | None = Field(None, ge=0, description="cost per cell of distance from the prior pose")
    residual_min_cell: float | None = Field(None, ge=0, le=1, description="a residual cell is one explained by less")


def perception_config(config, object_height_m: float, wall_height_m: float):
    """The ``PerceptionConfig`` (with its ``match``, the ``MatchConfig``) for objects and walls this
    tall, with ``config.perception``'s overrides (``config``: a RuntimeConfig)."""
    from npmo.perception.pipeline import PerceptionConfig  # here: perception loads its compiled kernels

    derived = PerceptionConfig.for_object_height(object_height_m, wall_height_m)
    settings = config.perception
    match = dataclasses.replace(derived.match, **settings.matching.given())
    return dataclasses.replace(derived, match=match, **settings.pipeline.given())
