# timm backbone (features_only). Set pretrained=true with weights_path=/path/to/resnet18.safetensors (a timm
# classification checkpoint) where the hub cannot be reached.
_target_: mixdepth.networks.TimmEncoder
name: resnet18
pretrained: false
weights_path: null
