"""Regenerate the committed MJCF files in models/ from the presets (run after changing mjcf.py)."""

from pathlib import Path

from fjmj.mjcf import committed_models

MODELS = Path(__file__).resolve().parent.parent / "models"

if __name__ == "__main__":
    for name, xml in committed_models().items():
        (MODELS / name).write_text(xml)
        print(f"wrote models/{name}")
