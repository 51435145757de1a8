# HR-Depth decoder (nested skips with fSE fusion); channels filled in from the encoder and the model.
_target_: mixdepth.networks.HRDepthDecoder
_partial_: true
num_scales: 4
