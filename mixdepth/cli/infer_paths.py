"""Safety checks of ``mixdepth-infer``'s input and output paths, run before any model is loaded or file written.

- no ``input=`` (or an empty one): a clear error instead of a ``TypeError``;
- an ``output`` folder equal to, or inside, a folder ``input``: refused (the outputs would be read back as inputs
  on the next run, and with ``recursive=true`` on this one);
- a folder with no file to process: an error (nothing would be written, silently);
- outputs that already exist: refused, naming the first ones, unless ``overwrite=true``.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

__all__ = ["InferPathError", "MIN_IMAGE_SIDE", "check_input_output", "existing_outputs", "output_suffixes"]

# The smallest image side mixdepth-infer accepts: below this the network input is upsampled from (almost) nothing
# and the outputs (colour maps, point clouds) are meaningless.
MIN_IMAGE_SIDE = 8


class InferPathError(ValueError):
    """A bad ``input`` / ``output`` combination of ``mixdepth-infer`` (the message names the path at fault)."""


def output_suffixes(mixture: bool, ply: bool) -> tuple[str, ...]:
    """The file name suffixes ``write_outputs`` writes per image ``NAME`` (``NAME`` + suffix)."""
    suffixes = ["_depth.png", "_depth.npy", "_depth_color.png"]
    if mixture:
        suffixes += ["_alpha.png", "_uncertainty.png", "_uncertainty.npy"]
    if ply:
        suffixes.append(".ply")
    return tuple(suffixes)


def check_input_output(input_path: str | Path | None, output: str | Path | None) -> tuple[Path, Path]:
    """Validate ``input=`` and ``output=`` before anything is read or written.

    Returns:
        ``(input, output)`` as paths.

    Raises:
        InferPathError: no input or output given, or the output is the input folder or inside it.
        FileNotFoundError: the input does not exist.
    """
    if input_path is None or str(input_path).strip() in ("", "???"):
        raise InferPathError("no input given: set input=IMAGE_FILE or input=FOLDER")
    if output is None or str(output).strip() in ("", "???"):
        raise InferPathError("no output given: set output=FOLDER")
    source, target = Path(str(input_path)), Path(str(output))
    if not source.exists():
        raise FileNotFoundError(f"input not found: {source}")
    if source.is_dir():
        inside = target.resolve() == source.resolve() or source.resolve() in target.resolve().parents
        if inside:
            raise InferPathError(
                f"output={target} is inside input={source}: the outputs would be read back as inputs; "
                "choose an output folder outside the input folder"
            )
    elif target.exists() and not target.is_dir():
        raise InferPathError(f"output={target} is a file, not a folder")
    return source, target


def existing_outputs(output_dir: Path, names: Iterable[str], suffixes: Iterable[str]) -> list[Path]:
    """The files among ``output_dir / (name + suffix)`` that already exist."""
    suffixes = tuple(suffixes)
    return [output_dir / f"{name}{s}" for name in names for s in suffixes if (output_dir / f"{name}{s}").exists()]
