"""Column resolution: the layout, and the source column of each role.

Shared by the CSV, Parquet and DataFrame loaders, so that every source is
matched the same way (exact, then stripped, then caseless names, then names
followed by a unit, ``TI-101.PV [degF]``) and a missing column is reported
with the closest names the file has. In the wide layout the units in the
matched headers are adopted (:mod:`rcatool.io.headers`).
"""

from __future__ import annotations

import difflib

from rcatool.errors import InputError
from rcatool.io.context import ReadContext
from rcatool.io.headers import match_decorated, take_header_units
from rcatool.io.logconfig import OPTIONAL_SIGNALS, REQUIRED_SIGNALS, LogConfig

__all__ = ["resolve_columns", "closest_names"]


def _match(wanted: str, names: list[str]) -> str | None:
    """Find `wanted` among `names`: exact, stripped, caseless, then with a unit."""
    if wanted in names:
        return wanted
    stripped = [n for n in names if n.strip() == wanted.strip()]
    if len(stripped) == 1:
        return stripped[0]
    caseless = [n for n in names if n.strip().lower() == wanted.strip().lower()]
    if len(caseless) == 1:
        return caseless[0]
    return None if caseless else match_decorated(wanted, names)


def resolve_columns(ctx: ReadContext,
                    names: list[str]) -> tuple[str, dict[str, str]]:
    """Choose the layout and map roles onto source column names."""
    cfg = ctx.cfg
    layout = cfg.layout
    if layout == "auto":
        layout = _auto_layout(cfg, names)
    if layout == "wide":
        roles = {"time": cfg.time_source}
        roles.update({s: cfg.source_of(s) for s in REQUIRED_SIGNALS})
        optional = {s: cfg.source_of(s) for s in OPTIONAL_SIGNALS}
    else:
        roles = {"tag": cfg.tag_column, "time": cfg.time_source,
                 "value": cfg.value_column}
        optional = {"quality": cfg.quality_column}
    found, missing = _find_roles(roles, names)
    for role, src in optional.items():
        hit = _match(src, names)
        if hit is not None:
            found[role] = hit
        elif role in cfg.mapping:
            missing[role] = src
    if missing:
        raise _missing_error(ctx, missing, names, layout, set(found.values()))
    _check_duplicates(ctx, found, names)
    if layout == "wide":
        take_header_units(ctx, found)
    return layout, found


def _auto_layout(cfg: LogConfig, names: list[str]) -> str:
    wide = [cfg.time_source] + [cfg.source_of(s) for s in REQUIRED_SIGNALS]
    if all(_match(w, names) is not None for w in wide):
        return "wide"
    long_ = (cfg.tag_column, cfg.value_column, cfg.time_source)
    if all(_match(w, names) is not None for w in long_):
        return "long"
    return "wide"


def _find_roles(roles: dict[str, str], names: list[str]):
    found, missing = {}, {}
    for role, src in roles.items():
        hit = _match(src, names)
        if hit is None:
            missing[role] = src
        else:
            found[role] = hit
    return found, missing


def closest_names(word: str, names: list[str], used: set[str]) -> list[str]:
    """Up to 3 names like `word` (difflib, then prefix), not already used."""
    free = [n for n in names if n not in used]
    close = difflib.get_close_matches(word, free, n=2, cutoff=0.4)
    close += [n for n in free if n.lower().startswith(word.lower())
              and n not in close][:1]
    return close


def _missing_error(ctx: ReadContext, missing: dict[str, str], names: list[str],
                   layout: str, used: set[str]) -> InputError:
    parts, hints = [], []
    for role, src in missing.items():
        parts.append(repr(src) if role == src else f"{role!r} (looked for "
                     f"{src!r})")
        close = closest_names(src, names, used)
        if close:
            hints.append(f"{src!r} -> " + " or ".join(map(repr, close)))
    shown = ", ".join(map(repr, names[:20])) + (" ..." if len(names) > 20
                                               else "")
    msg = (f"missing column(s) {', '.join(parts)} ({layout} layout). "
           f"The file has column(s): {shown or '(none)'}.")
    if hints:
        msg += " Closest names: " + "; ".join(hints) + "."
    if len(names) == 1 and any(d in names[0] for d in ",;\t|"):
        msg += " Only one column was found: is the delimiter right?"
    if layout == "wide" and {"tag", "value"} <= {n.lower() for n in names}:
        msg += " This looks like the long historian layout: set layout = 'long'."
    msg += " Map columns with [log.mapping] or --map NAME=COLUMN."
    return ctx.error(msg, column=next(iter(missing)))


def _check_duplicates(ctx: ReadContext, found: dict[str, str],
                      names: list[str]):
    for role, name in found.items():
        count = names.count(name)
        if count > 1:
            raise ctx.error(f"column {name!r} appears {count} times in the "
                            "header; expected unique column names",
                            column=role)
