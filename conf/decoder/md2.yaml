# Monodepth2 decoder; channels and input size are filled in from the encoder and the model.
_target_: mixdepth.networks.MD2Decoder
_partial_: true
num_scales: 4
