"""The program-embedding VAE of HPRL (SPEC §5): model, data, training, checkpoints, decoding."""
