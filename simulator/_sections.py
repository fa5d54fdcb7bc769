"""Registry of optional scene sections (bodies, contact, loads).

The scene loader (``simulator._scene``) knows the core sections; any module
that adds a kind of body or load registers a :class:`Section` here at import
time. A scene assembles a section's components only when the scene declares
that section, so undeclared bodies are never built and cost nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

__all__ = ["Section", "SECTIONS", "register_section"]


@dataclass(frozen=True)
class Section:
    """One optional top-level TOML table (``[name]``) or array of tables (``[[name]]``).

    Attributes
    ----------
    name : str
        The TOML key.
    parse : callable
        ``parse(raw, *, file, scene) -> resolved``: validate the raw TOML value
        (raise :class:`filwind.UserError` naming ``name.key`` and the value) and
        return it with defaults filled. ``scene`` is the already-resolved core
        scene (a dict), for cross-checks such as "the vane must reach the
        filament path".
    build : callable
        ``build(resolved, model) -> list[ForceComponent]``: the components to
        add to the assembled model.
    doc : str
        One line for the scene-file documentation.
    """

    name: str
    parse: Callable[..., Any]
    build: Callable[..., list]
    doc: str = ""


SECTIONS: dict[str, Section] = {}


def register_section(section: Section) -> Section:
    """Add `section` to :data:`SECTIONS`; a name may be registered once."""
    if section.name in SECTIONS and SECTIONS[section.name] is not section:
        raise RuntimeError(f"scene section {section.name!r} is already registered")
    SECTIONS[section.name] = section
    return section
