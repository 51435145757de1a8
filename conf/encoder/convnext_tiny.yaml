# timm backbone (features_only). Set pretrained=true with weights_path=/path/to/convnext_tiny.safetensors (a timm
# classification checkpoint) where the hub cannot be reached.
_target_: mixdepth.networks.TimmEncoder
name: convnext_tiny
pretrained: false
weights_path: null
# A stride-2 map from a small convolution of the image, for the decoders' stride-2 skip (ConvNeXt starts at
# stride 4; a ResNet has one). See mixdepth.networks.TimmEncoder.
stem_skip: false
# A stride-1 map (two convolutions of the image) joined at the decoders' last, full-resolution level.
image_skip: false
