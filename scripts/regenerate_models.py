"""Regenerate the committed MJCF files in models/ from the presets (run after changing mjcf.py)."""

from fjmj import data
from fjmj.mjcf import committed_models

MODELS = data.MODELS

if __name__ == "__main__":
    for name, xml in committed_models().items():
        (MODELS / name).write_text(xml)
        print(f"wrote models/{name}")
