"""The settings of the VAE and of its training: typed, documented, turned into CLI flags.

Kept apart from the PyTorch modules so that `karel --help` and the flag parsing of
`karel train-vae` do not import torch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from karel_lang.config import option
from karel_lang.errors import KarelValueError
from karel_lang.grammar import GRAMMAR_VERSION
from karel_lang.vocab import Vocabulary, get_vocabulary
from karel_lang.world import HPRL_CHANNELS

__all__ = ["PRESETS", "ModelConfig", "Preset", "TrainConfig", "preset"]


@dataclass(frozen=True, slots=True)
class ModelConfig:
    """The architecture of a `ProgramVAE`; stored in every checkpoint and checked on load."""

    vocab: str = option("hprl", "token vocabulary (hprl: 35 classes, leaps: 51)")
    latent: int = option(
        64, "size of the program embedding z (the paper's ablation: 16..256)", minimum=1
    )
    hidden: int = option(256, "GRU units of the encoder and of the decoder", minimum=1)
    compressed: int = option(
        64,
        "width of the compression layer between the encoder GRU and mu / log sigma (SPEC: 64; "
        "HPRL's code ties it to the latent size, set it equal to --latent for that); 0: no "
        "compression layers (LEAPS: mu and log sigma read the GRU state and z is the "
        "decoder's, so --latent must equal --hidden)",
        minimum=0,
    )
    executor_hidden: int = option(
        64,
        "GRU units of the neural program executor (SPEC: 64, h0 = z, or a projection of z "
        "when the latent size differs; HPRL's code ties it to the latent size)",
    )
    max_len: int = option(
        40,
        "longest program the decoder emits, in tokens, DEF included (so at most max_len - 1 "
        "decoding steps; the dataset keeps programs of fewer than 40 tokens)",
    )
    latent_std: float = option(
        0.1, "standard deviation of eps in z = mu + sigma * eps (HPRL 0.1, LEAPS 1)", minimum=0
    )
    squash: bool = option(
        True,
        "z = tanh(mu + sigma * eps), embeddings in (-1, 1)^latent (HPRL); --no-squash: "
        "z = mu + sigma * eps (LEAPS)",
    )
    height: int = option(8, "rows of the executor's state input")
    width: int = option(8, "columns of the executor's state input")
    channels: int = option(HPRL_CHANNELS, "channels of the executor's one-hot state input")

    def __post_init__(self) -> None:
        get_vocabulary(self.vocab)
        for name in ("latent", "hidden", "compressed", "executor_hidden"):
            value = getattr(self, name)
            low = 0 if name == "compressed" else 1
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise KarelValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.compressed == 0 and self.latent != self.hidden:
            raise KarelValueError(
                f"without a compression layer (compressed=0) z is the decoder's GRU state, so "
                f"latent ({self.latent}) must equal hidden ({self.hidden})"
            )
        if not isinstance(self.squash, bool):
            raise KarelValueError(f"squash must be true or false, got {self.squash!r}")
        if not isinstance(self.max_len, int) or self.max_len < 5:
            raise KarelValueError(
                f"max_len must be at least 5 (the shortest program, DEF run m( move m)), "
                f"got {self.max_len!r}"
            )
        if self.height < 5 or self.width < 5:
            raise KarelValueError(
                f"the executor's CNN needs states of at least 5x5 cells, got "
                f"{self.height}x{self.width}"
            )
        if not self.latent_std >= 0.0:
            raise KarelValueError(f"latent_std must be >= 0, got {self.latent_std!r}")

    @property
    def vocabulary(self) -> Vocabulary:
        return get_vocabulary(self.vocab)

    def to_json(self) -> dict[str, Any]:
        """Every field, plus the vocabulary's tokens and the grammar version it was built on."""
        return {
            **dataclasses.asdict(self),
            "tokens": list(self.vocabulary.tokens),
            "grammar_version": GRAMMAR_VERSION,
        }


@dataclass(frozen=True)
class TrainConfig:
    """How `karel train-vae` trains (the model's shape is `ModelConfig`)."""

    epochs: int = option(30, "passes over the training split (HPRL: 30)", minimum=1)
    batch_size: int = option(256, "programs per step (HPRL: 256)", minimum=1)
    lr: float = option(1e-3, "Adam learning rate (HPRL: 1e-3)", above=0)
    beta: float = option(0.1, "weight of the KL term (HPRL: 0.1)", minimum=0)
    executor_weight: float = option(
        1.0, "lambda: weight of the executor's cross-entropy (HPRL: 1; 0 skips the executor)"
    )
    lr_step: int = option(10, "StepLR period in epochs (HPRL: 10)", minimum=1)
    lr_gamma: float = option(0.95, "StepLR factor (HPRL: 0.95)", above=0, maximum=1)
    seed: int = option(0, "seed of the initial weights, the batch order and eps", minimum=0)
    threads: int = option(
        1,
        "torch CPU threads (0: torch's default); on a busy machine 1 is fastest (2 threads on "
        "this shared 2-core machine were slower than 1 in every measurement)",
        minimum=0,
    )
    split_step: bool = option(
        False,
        "run the executor's part of each step on a second thread beside the decoder's (the "
        "same gradients; 3% faster in wall time on the idle 2-core machine, slower under load)",
    )
    processes: int = option(
        1,
        "data-parallel training processes on CPU: each computes the gradients of its slice of "
        "every batch (the same training as one process, up to float rounding); 2 uses both "
        "cores of a 2-core machine",
        minimum=1,
    )
    device: str = option("cpu", "torch device to train on, e.g. cpu or cuda")
    train_programs: int | None = option(
        None, "train on the first N training programs only", minimum=1
    )
    validation_programs: int | None = option(
        None, "measure on the first N validation programs only", minimum=1
    )
    eval_batch: int = option(
        1024, "programs per batch when measuring the validation split", minimum=1
    )
    checkpoint_minutes: float = option(
        10.0, "also rewrite last.pt within an epoch after this many minutes"
    )

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "lr_step", "eval_batch"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise KarelValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("lr", "lr_gamma"):
            if not getattr(self, name) > 0:
                raise KarelValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("beta", "executor_weight", "checkpoint_minutes"):
            if not getattr(self, name) >= 0:
                raise KarelValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.threads < 0:
            raise KarelValueError(f"threads must be >= 0, got {self.threads}")
        processes = self.processes
        if not isinstance(processes, int) or isinstance(processes, bool) or processes < 1:
            raise KarelValueError(f"processes must be a positive integer, got {self.processes!r}")
        if self.processes > 1 and self.split_step:
            raise KarelValueError(
                "split_step and processes > 1 are two ways of using a second core; choose one "
                "(processes is the faster)"
            )
        if not isinstance(self.device, str) or not self.device:
            raise KarelValueError(f"device must be a torch device name, got {self.device!r}")

    @property
    def uses_executor(self) -> bool:
        return self.executor_weight > 0


@dataclass(frozen=True)
class Preset:
    """A named model and its training, as settings that differ from the defaults (HPRL's)."""

    name: str
    description: str
    model: dict[str, Any]
    train: dict[str, Any]


_LEAPS_MODEL: dict[str, Any] = {
    "latent": 256, "hidden": 256, "compressed": 0, "executor_hidden": 256, "latent_std": 1.0,
    "squash": False, "max_len": 45,
}  # fmt: skip

PRESETS: dict[str, Preset] = {
    "hprl": Preset(
        "hprl",
        "HPRL's VAE (SPEC section 5): GRU(256), compression to a 64-d tanh-squashed latent, "
        "executor GRU(64), loss = program CE + 0.1 KL + executor CE, 30 epochs",
        {},
        {},
    ),
    # clvrai/leaps pretrain/cfg.py with its README's LEAPS command (--num_lstm_cell_units 256
    # --loss.latent_loss_coef 0.1 --optimizer.params.lr 1e-3 --train.batch_size 256): the
    # latent is the GRU's 256-d state (no compression layer), eps ~ N(0, 1), no tanh
    # (tanh_after_sample False), the condition policy (our executor) at 256 units with h0 = z
    # and loss weight 1 (condition_loss_coef), 45-token programs, 150 epochs (max_epoch).
    # LEAPS's third term, the program behaviour loss trained with REINFORCE (its
    # `supervisedRL` algorithm), is not implemented.
    "leaps": Preset(
        "leaps",
        "LEAPS's VAE (clvrai/leaps pretrain/cfg.py and its README command): no compression, "
        "256-d latent = GRU state, eps ~ N(0, 1), no tanh, executor GRU(256) with weight 1, "
        "150 epochs; without LEAPS's REINFORCE program behaviour loss",
        _LEAPS_MODEL,
        {"epochs": 150, "beta": 0.1, "executor_weight": 1.0, "lr": 1e-3, "batch_size": 256},
    ),
    # LEAPS's README ablation LEAPSP (--loss.condition_loss_coef 0.0): program reconstruction
    # and KL only.
    "leaps-p": Preset(
        "leaps-p",
        "LEAPS's model without the latent behaviour loss (its LEAPSP ablation: program CE + "
        "0.1 KL only)",
        _LEAPS_MODEL,
        {"epochs": 150, "beta": 0.1, "executor_weight": 0.0, "lr": 1e-3, "batch_size": 256},
    ),
}
"""`karel train-vae --preset NAME`; flags given beside it override its values."""


def preset(name: str) -> Preset:
    """The preset `name`, or a KarelValueError listing them."""
    try:
        return PRESETS[name]
    except KeyError:
        raise KarelValueError(
            f"unknown VAE preset {name!r}; choose one of {', '.join(PRESETS)}"
        ) from None
