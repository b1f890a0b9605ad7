"""``cyclecli warmup``: compile the model's hot path into numba's cache ahead of the first run."""

from __future__ import annotations

import click


@click.command("warmup")
@click.option("--model", "model_path", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Model TOML file (default: the shipped Neptune & Hull 1998 model).")
def command(model_path):
    """Compile (or load from the cache) what `simulate` and `optimize` use, so the first real run starts at once.

    The compiled code is cached on disk (numba's cache: NUMBA_CACHE_DIR if set, else __pycache__ next to the
    sources); a second warmup only loads it.
    """
    import os

    from cyclecli.cli._common import console
    from cyclecli.model.model import load_model
    from cyclecli.model.simulate import hot_path_cached, warm_up

    model = load_model(model_path)
    cached = hot_path_cached()
    what = "loading the compiled model from the cache" if cached else "compiling the model (first run only)"
    with console.status(f"{what}..."):
        seconds = warm_up(model)
    where = os.environ.get("NUMBA_CACHE_DIR") or "__pycache__ next to the sources"
    console.print(f"model ready in {seconds:.1f} s (numba cache: {where})")
