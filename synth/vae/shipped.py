"""The models shipped with the package (`synth/vae/pretrained/NAME/`), and how `--model` finds them.

Every command and experiment file that takes a VAE takes either a model directory (`karel
train-vae --out`) or the name of a shipped model. A path that exists wins over a name, so a
local directory called `leaps-256` is never shadowed; no value means the default model,
HPRL's 64-d embedding, the space HPRL's meta-policy acts in.
"""

from __future__ import annotations

from pathlib import Path

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
"""Where the shipped models live, one directory each (`model.pt`, `config.json`, `metrics.csv`)."""

DEFAULT_MODEL = "hprl-64"
"""The shipped model used when none is given."""


def shipped_models() -> tuple[str, ...]:
    """The names of the shipped models present in this installation, sorted."""
    if not PRETRAINED_DIR.is_dir():
        return ()
    return tuple(sorted(d.name for d in PRETRAINED_DIR.iterdir() if (d / "model.pt").is_file()))


def model_directory(value: str | Path | None) -> Path:
    """The model directory (or `.pt` file) that a `--model` value names.

    None: the default shipped model. An existing path: itself. The name of a shipped model:
    its directory. Anything else is returned as given, so that the loader's error names the
    path the user typed.
    """
    if value is None or value == "":
        return PRETRAINED_DIR / DEFAULT_MODEL
    path = Path(value)
    if path.exists():
        return path
    if path.name == str(value) and (PRETRAINED_DIR / path.name / "model.pt").is_file():
        return PRETRAINED_DIR / path.name
    return path


MODEL_HELP = (
    "VAE: a model directory (karel train-vae --out) or a shipped model's name "
    f"({', '.join(shipped_models())}); default: the shipped {DEFAULT_MODEL}"
)
"""The one help text of every `--model` option."""
