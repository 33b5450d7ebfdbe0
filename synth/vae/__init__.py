"""The program-embedding VAE of HPRL (SPEC §5).

- `synth.vae.config`: `ModelConfig` (architecture) and `TrainConfig` (training), torch-free;
- `synth.vae.model`: the PyTorch modules (`ProgramVAE`: encoder, masked decoder, executor);
- `synth.vae.data`: programs and demonstrations in compact memory, batches, dataset reading;
- `synth.vae.train`: the training loop (`karel train-vae`) and the reconstruction metrics;
- `synth.vae.checkpoint`: checked, atomic checkpoints (`load_model(MODEL_DIR)`);
- `synth.vae.decode`: batched greedy / sampled decoding under the grammar masks;
- `synth.vae.shipped`: the shipped models and how a `--model` value (path or name) finds one.

Only the configurations are imported here, so `import synth.vae` does not load PyTorch.
"""

from synth.vae.config import ModelConfig, TrainConfig

__all__ = ["ModelConfig", "TrainConfig"]
