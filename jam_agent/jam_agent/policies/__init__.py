"""The shipped default policy: trained by this project's own trainer (jam train), see its README."""
from pathlib import Path
from typing import Optional

DEFAULT_POLICY = Path(__file__).with_name("default_paper_2v2.safetensors")


def default_policy_path() -> Optional[Path]:
    return DEFAULT_POLICY if DEFAULT_POLICY.exists() else None
