"""Policies: the paper's reference controller (eq. 13) and the adapter that runs it on raw features.

Imports :mod:`omniform_env.env` (for the observation layouts) and below.
"""

from .features import FeaturesAdapter
from .filtered import FilteredReferencePolicy
from .reference import FeedbackLinearizationPolicy, feedback_linearization

__all__ = ["FeedbackLinearizationPolicy", "FeaturesAdapter", "FilteredReferencePolicy", "feedback_linearization"]
