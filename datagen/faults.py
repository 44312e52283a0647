"""The fault vocabulary: the class names, the defect kinds each class has, and the defect sizes.

A class is 'healthy', a defect kind ('inner', 'outer', 'ball': a spall on the inner or outer
race, a pit on a ball), 'compound' (= ball + outer race, the reference paper's case) or distinct
kinds joined by '+' ('inner+outer'). The configs, the generator, the command line and the
dataset files all use these names.
"""

from __future__ import annotations

import re

HEALTHY = "healthy"
"""The class of a bearing without a defect: the class whose windows called faulty are false
alarms."""
DEFECT_KINDS = ("inner", "outer", "ball")
"""The defect kinds: the names of the [defects.KIND] config sections and of the defects'
conditions (`outer_width`, ...)."""
FAULTS = (HEALTHY, "inner", "outer", "ball", "compound")
"""The named classes in label order: the classes of `datagen simulate` and the default classes
of `datagen generate`."""
CLASS_ALIASES = {HEALTHY: (), "compound": ("ball", "outer")}
"""Classes that are not a '+'-joined list of their defect kinds."""
UNKNOWN = "unknown"
"""The label of a sample whose class nobody knows (an unlabelled recording of a user's
machine, `diagnosis import manifest`): a label name that is no class, so nothing is scored
against it and `datagen generate --match` simulates every class for it."""
SIZE_KEYS = {"outer": "width", "inner": "width", "ball": "diameter"}
"""The size (m) of each defect kind: a race spall's chord `width`, a ball pit's `diameter`; the
key of its [defects.KIND] section and the field of its defect dataclass."""


def class_defects(name: str) -> tuple[str, ...]:
    """Defect kinds of a class name (see the module docstring), in the name's order. Raises
    ValueError naming the allowed classes."""
    if name in CLASS_ALIASES:
        return CLASS_ALIASES[name]
    kinds = tuple(name.split("+"))
    if not kinds or any(k not in DEFECT_KINDS for k in kinds) or len(set(kinds)) != len(kinds):
        raise ValueError(
            f"dataset.classes: unknown class {name!r}; allowed: healthy, compound, "
            f"{', '.join(DEFECT_KINDS)} or distinct kinds joined by '+' (e.g. 'inner+outer')"
        )
    return kinds


LABEL_ALIASES = {
    "healthy": "healthy",
    "normal": "healthy",
    "baseline": "healthy",
    "inner": "inner",
    "inner race": "inner",
    "inner ring": "inner",
    "ir": "inner",
    "outer": "outer",
    "outer race": "outer",
    "outer ring": "outer",
    "or": "outer",
    "ball": "ball",
    "b": "ball",
    "roller": "ball",
    "rolling element": "ball",
}
"""Label names people write (case, '_', '-' and repeated spaces ignored) -> class name: what
``diagnosis import manifest`` accepts and how ``diagnosis evaluate`` matches the classes of a
file and of a model."""


def alias_class(text: str) -> str | None:
    """The class name `LABEL_ALIASES` gives `text`, None where it gives none."""
    return LABEL_ALIASES.get(" ".join(re.sub(r"[_\-]", " ", text).lower().split()))


def canonical_label(name: str) -> str:
    """`name` as a class name: an alias's class ('Outer', 'IR' -> 'outer', 'inner'), any
    other name (compound, 'inner+outer', a class of the user's) unchanged."""
    return alias_class(name) or name
