"""Layer 0: the optional extras of ``pyproject.toml``, named the one way in every message.

The clone is where rip-gym is installed from (the README's quickstart), so a missing
extra is installed there: ``pip install -e ".[rig]"``, as the pages say it.
"""

from __future__ import annotations

__all__ = ["install_hint", "missing_extra"]


def install_hint(extra: str) -> str:
    """The command that installs the optional dependencies of `extra` (``rl``, ``rig``, ...)."""
    return f'pip install -e ".[{extra}]"'


def missing_extra(needs: str, extra: str, detail: str = "") -> ImportError:
    """The ImportError to raise when what `needs` says (``"a rig needs pyserial"``) is not
    installed: it names the command of `extra`, and `detail` (the import's own error) if given."""
    text = f"{needs}, the {extra} extra: {install_hint(extra)} in the clone"
    return ImportError(f"{text} ({detail})" if detail else text)
