# The paper's r: seven 5x5 convs with 256 filters, 1024 filters of 13x13 extent, then C_F 1x1 filters.
preset: paper
hidden: 256
num_convs: 7
kernel_size: 5
wide: 1024
wide_kernel: dilated   # dilated: 5x5 with dilation 3 (the authors' code); dense: a true 13x13 conv (the paper's text)
width: 1.0
batch_norm: false
residual: false        # true: predict F_t + r(.) (not in the paper)
motion: false          # true: the older frames as their changes to the newest, F_t - F_{t-j} (not in the paper)
frame_channels: null   # an int: one 1x1 conv shared by the older frames (not in the paper)
history_init: default  # zero: the first layer starts blind to the older frames (not in the paper)
