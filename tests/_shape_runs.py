"""What the shape-prior tests share: a tiny ``mace train shapes`` model and run (seconds)."""

#: A tiny model and run (seconds).
TINY = {
    "points": 128,
    "latent_dim": 8,
    "batch_size": 8,
    "encoder_points": 32,
    "threads": 1,
    "log_every": 0,
    "model": {
        "encoder_channels": [16, 32],
        "encoder_hidden": 32,
        "decoder_channels": [32, 64],
    },
}
