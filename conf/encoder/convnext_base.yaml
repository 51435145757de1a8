# timm backbone (features_only). Set pretrained=true with weights_path=/path/to/convnext_base.safetensors (a timm
# classification checkpoint) where the hub cannot be reached.
_target_: mixdepth.networks.TimmEncoder
name: convnext_base
pretrained: false
weights_path: null
