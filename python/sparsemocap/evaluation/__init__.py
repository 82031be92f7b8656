"""Evaluation of reconstructions: metrics, baselines and protocols.

* :mod:`~sparsemocap.evaluation.metrics` — the main metric (RMS joint
  position error in cm, root-relative, heading frame, on the test
  performer's skeleton), per-joint error, joint angle errors, jitter:
  :func:`evaluate_take`, :func:`summarize`.
* :mod:`~sparsemocap.evaluation.baselines` — :func:`mean_pose`,
  :func:`nearest_neighbour`, :func:`oracle_floor`, each returning
  reconstructed rotations ``[T, J, 4]``.
* :mod:`~sparsemocap.evaluation.protocols` — leave-one-performer-out and
  leave-one-take-out folds, the held-out check, test-take preparation and
  :func:`run_baselines`.

``docs/evaluation.md`` defines every metric exactly.
"""

from __future__ import annotations

from .baselines import (
    BASELINES,
    RetargetedPoses,
    chordal_mean,
    mean_pose,
    nearest_neighbour,
    oracle_floor,
    run_baselines,
)
from .metrics import (
    JOINT_SETS,
    Summary,
    TakeMetrics,
    evaluate_take,
    evaluated_nodes,
    geodesic_angle,
    heading_frame_orientations,
    heading_frame_positions,
    jitter,
    joint_distances,
    joint_set_nodes,
    reduced_nodes,
    rms_error,
    rotating_nodes,
    summarize,
)
from .protocols import (
    PROTOCOLS,
    Fold,
    check_held_out,
    database_mask,
    prepare_test_take,
    split_leave_one_performer_out,
    split_leave_one_take_out,
)

__all__ = [
    "JOINT_SETS",
    "TakeMetrics",
    "Summary",
    "evaluate_take",
    "summarize",
    "evaluated_nodes",
    "reduced_nodes",
    "joint_set_nodes",
    "rotating_nodes",
    "heading_frame_positions",
    "heading_frame_orientations",
    "rms_error",
    "joint_distances",
    "geodesic_angle",
    "jitter",
    "chordal_mean",
    "mean_pose",
    "nearest_neighbour",
    "RetargetedPoses",
    "oracle_floor",
    "PROTOCOLS",
    "BASELINES",
    "Fold",
    "split_leave_one_performer_out",
    "split_leave_one_take_out",
    "database_mask",
    "check_held_out",
    "prepare_test_take",
    "run_baselines",
]
