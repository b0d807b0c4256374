"""savo's networks: flow encoder, LSTM, DispNet, PoseNet, discriminators, and SfMLearner's baseline nets."""

from .disc import PatchGAN, WGANCritic
from .disp import DispNet, SfMDispNet
from .flow import FlowEncoder, SequenceModel
from .pose import POSE_SCALINGS, PoseNet, SfMPoseNet, in_depth_units, scale_translation

__all__ = ["FlowEncoder", "SequenceModel", "DispNet", "PoseNet", "WGANCritic", "PatchGAN",
           "SfMDispNet", "SfMPoseNet"]
