"""Neural networks: timm encoders, MD2 and HR-Depth disparity decoders, pose network."""

from mixdepth.networks.depth import DECODER_KINDS, DepthNet, build_decoder
from mixdepth.networks.encoder import TimmEncoder, create_feature_model
from mixdepth.networks.hrdepth_decoder import FeatureFusionSE, HRDepthDecoder
from mixdepth.networks.md2_decoder import MD2Decoder
from mixdepth.networks.pose import PoseNet

__all__ = [
    "DECODER_KINDS",
    "DepthNet",
    "FeatureFusionSE",
    "HRDepthDecoder",
    "MD2Decoder",
    "PoseNet",
    "TimmEncoder",
    "build_decoder",
    "create_feature_model",
]
