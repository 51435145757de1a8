# timm backbone (features_only). Set pretrained=true with weights_path=/path/to/resnet50.safetensors (a timm
# classification checkpoint) where the hub cannot be reached.
_target_: mixdepth.networks.TimmEncoder
name: resnet50
pretrained: false
weights_path: null
# No effect here: a ResNet already has a stride-2 map (kept so that a sweep can set it for every encoder).
stem_skip: false
# A stride-1 map (two convolutions of the image) joined at the decoders' last, full-resolution level.
image_skip: false
