"""Perception: from tracked points to the paper's estimates (eqs. 3, 4, 14, 15) and the tracker that runs them.

Imports :mod:`omniform_env.geometry` and :mod:`omniform_env.vision.config`
only: everything here works on image measurements, never on the world state.
"""

from .estimators import ego_motion, leader_term, rigid_motion_frames, static_ground_consensus
from .segmentation import SEGMENTATION_METHODS, flow_matrix, matrix_flows, misclassification_rate, segment_motions
from .tracker import VisionPipeline

__all__ = ["ego_motion", "leader_term", "rigid_motion_frames", "static_ground_consensus", "SEGMENTATION_METHODS",
           "flow_matrix", "matrix_flows", "misclassification_rate", "segment_motions", "VisionPipeline"]
