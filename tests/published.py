"""What the project publishes: the README and the documentation site's pages (``docs/**/*.md``).

The tests that run the Python blocks and pin the published numbers read every page, so
that a section can move between the README and the site without its test losing it.
"""

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
#: The README, then the site's pages in the order of their paths.
PAGES = (README, *sorted(DOCS.rglob("*.md")))


def read(page: pathlib.Path) -> str:
    """The text of `page`."""
    return page.read_text(encoding="utf-8")


def page_name(page: pathlib.Path) -> str:
    """`page` as a path from the clone's root, as messages name it."""
    return page.relative_to(ROOT).as_posix()


def python_blocks() -> dict[str, str]:
    """Every ```python block of the pages, each once: {"page:N" of its first place: code}.

    The README's example is also Getting started's first episode; it runs once.
    """
    blocks: dict[str, str] = {}
    for page in PAGES:
        for i, code in enumerate(re.findall(r"^```python\n(.*?)^```", read(page), flags=re.S | re.M)):
            if code not in blocks.values():
                blocks[f"{page_name(page)}:{i}"] = code
    return blocks
