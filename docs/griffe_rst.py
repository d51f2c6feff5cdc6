"""A Griffe extension for the API pages: the RST that the package's docstrings use, made Markdown.

The docstrings follow the numpy style, which mkdocstrings parses; their prose uses a few reStructuredText
constructs that Markdown does not know. Before mkdocstrings renders a docstring this extension rewrites

* roles -- ``:func:`name```, ``:class:`~pkg.mod.Name```, ``:meth:`title <target>``` -- as cross-references
  (``<autoref ... optional>``: a link where the target has an API page, plain code otherwise), resolving names
  in the object's own scope as Python would (its module's imports and members);
* doctest blocks (``>>>`` lines and their output) as fenced ``pycon`` code;
* a paragraph ending in ``::`` (the indented literal block after it is already a Markdown code block);
* simple tables (``===== =====`` borders) as pipe tables;
* definition lists outside the numpy sections (a ````term```` line followed by an indented description) as
  bullet lists.

It changes nothing in the package: the source docstrings stay as ``help()`` shows them. Loaded by
``mkdocs.yml`` (``plugins: mkdocstrings: handlers: python: options: extensions``).
"""

from __future__ import annotations

import importlib
import re

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|attr|data|exc|obj|const):`(~?)([^`]+?)`", re.S)
_EXPLICIT = re.compile(r"^(.*?)\s*<([^>]+)>$", re.S)
_BORDER = re.compile(r"^( *)=+( +=+)+ *$")
_SECTION_TITLES = {"parameters", "other parameters", "returns", "yields", "receives", "raises", "warns", "warnings",
                   "see also", "notes", "references", "examples", "attributes", "methods", "functions", "classes",
                   "modules", "params", "args", "arguments"}
_TYPED_SECTIONS = {"parameters", "other parameters", "returns", "yields", "receives", "attributes", "raises", "warns"}
_TOP = ("qcar_gym", "optimizers", "experiments")


def _lazy_export(path: str) -> str:
    """``qcar_gym.make_problem`` -> the module that defines it (the package face exports its names lazily)."""
    parts = path.split(".")
    if len(parts) >= 2 and parts[0] == "qcar_gym":
        try:
            exports = importlib.import_module("qcar_gym")._EXPORTS
        except Exception:  # noqa: BLE001 - a docs build never fails on a name it cannot place
            return path
        if parts[1] in exports:
            return ".".join([exports[parts[1]], *parts[1:]])
    return path


def _resolve(obj: griffe.Object, target: str) -> str:
    """The full path of ``target`` as written in ``obj``'s docstring (unchanged when it cannot be placed)."""
    target = target.strip().lstrip(".")
    if target.split(".")[0] in _TOP:
        return _lazy_export(target)
    head, _, rest = target.partition(".")
    try:
        full = obj.resolve(head)
    except Exception:  # noqa: BLE001 - NameResolutionError, or an alias that cannot be followed
        cls = obj if obj.is_class else obj.parent if obj.parent is not None and obj.parent.is_class else None
        try:  # a member the class inherits
            full = cls.all_members[head].path if cls is not None and head in cls.all_members else None
        except Exception:  # noqa: BLE001
            full = None
        if full is None:
            return target
    return _lazy_export(f"{full}.{rest}" if rest else full)


def _roles(obj: griffe.Object, text: str) -> str:
    def one(m: re.Match) -> str:
        tilde, body = m.group(1), re.sub(r"\s+", " ", m.group(2)).strip()
        explicit = _EXPLICIT.match(body)
        if explicit:
            title, target = explicit.group(1), explicit.group(2)
        else:
            target = body
            title = target.split(".")[-1] if tilde else target
        target = re.sub(r"\s+", "", target)
        title = title.replace("<", "&lt;").replace(">", "&gt;")
        return f'<autoref identifier="{_resolve(obj, target)}" optional><code>{title}</code></autoref>'

    return _ROLE.sub(one, text)


def _base_indent(lines: list[str], i: int) -> int:
    """The indentation of the heading of the section that line ``i`` is in."""
    for j in range(i, 0, -1):
        if _is_heading(lines, j - 1):
            return len(lines[j - 1]) - len(lines[j - 1].lstrip(" "))
    return 0


def _is_heading(lines: list[str], i: int) -> bool:
    return (i + 1 < len(lines) and lines[i].strip() != "" and re.fullmatch(r" *-{3,} *", lines[i + 1]) is not None
            and len(lines[i + 1].strip()) >= len(lines[i].strip()) - 1)


def _table(rows: list[str], indent: int) -> list[str]:
    """A simple RST table (its lines, borders included) as a Markdown pipe table."""
    border = rows[0]
    spans, start = [], None
    for j, ch in enumerate(border + " "):
        if ch == "=" and start is None:
            start = j
        elif ch != "=" and start is not None:
            spans.append((start, j))
            start = None
    cells: list[list[str]] = []
    header_done, header = False, None
    for line in rows[1:]:
        if _BORDER.match(line):
            if header is None and cells:
                header, cells = cells, []
            header_done = True
            continue
        ends = [s for s, _ in spans[1:]] + [None]
        row = [line[s:e].strip() if e else line[s:].strip() for (s, _), e in zip(spans, ends)]
        if cells and row[0] == "":  # continuation of the previous row
            cells[-1] = [f"{a} {b}".strip() for a, b in zip(cells[-1], row)]
        else:
            cells.append(row)
    del header_done
    if header is None:
        header, cells = cells[:1], cells[1:]
    pad = " " * indent
    out = [pad + "| " + " | ".join(h.replace("|", "\\|") for h in header[0]) + " |",
           pad + "|" + "---|" * len(spans)]
    out += [pad + "| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in cells]
    return ["", *out, ""]


def _blocks(text: str) -> str:
    """Doctest blocks, ``::`` paragraphs, simple tables and definition lists (see the module docstring)."""
    lines = text.split("\n")
    out: list[str] = []
    section = None  # the numpy section the line is in (lower-case title), None in the prose before any
    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        indent = len(line) - len(line.lstrip(" "))
        if _is_heading(lines, i):
            section = stripped.lower()
            out += [line, lines[i + 1]]
            i += 2
            continue
        if stripped.startswith(">>>"):
            j = i
            while j < len(lines) and lines[j].strip() and (len(lines[j]) - len(lines[j].lstrip(" "))) >= indent:
                j += 1
            pad = " " * indent
            out += ["", pad + "```pycon", *lines[i:j], pad + "```", ""]
            i = j
            continue
        if _BORDER.match(line):
            j, borders = i + 1, 1
            while j < len(lines) and borders < 3:
                if _BORDER.match(lines[j]):
                    borders += 1
                j += 1
            if borders == 3:
                out += _table(lines[i:j], indent)
                i = j
                continue
        if stripped == "::":
            i += 1
            continue
        if stripped.endswith("::") and not stripped.startswith(".."):
            out.append(line[:-1])
            i += 1
            continue
        if section in _TYPED_SECTIONS and stripped and indent == _base_indent(lines, i):
            # ``name : type`` (or a bare type in Returns): the type is shown as code already
            name, sep, kind = line.partition(" : ")
            out.append(f"{name}{sep}{kind.replace('``', '')}" if sep else line.replace("``", ""))
            i += 1
            continue
        prose = section is None or section not in _SECTION_TITLES
        previous_blank = (not out or not out[-1].strip() or out[-1].lstrip().startswith("- ``")
                          or re.fullmatch(r" *-{3,} *", out[-1]) is not None)
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        nxt_indent = len(nxt) - len(nxt.lstrip(" "))
        if (prose and previous_blank and stripped.startswith("``") and nxt.strip() and nxt_indent > indent
                and not nxt.lstrip().startswith(("*", "-", ">>>"))):
            j = i + 1
            desc = []
            while j < len(lines) and lines[j].strip() and len(lines[j]) - len(lines[j].lstrip(" ")) > indent:
                desc.append(lines[j].strip())
                j += 1
            out.append(" " * indent + f"- {stripped}: " + " ".join(desc))
            i = j
            continue
        out.append(line)
        i += 1
    return "\n".join(out)


def convert(obj: griffe.Object, text: str) -> str:
    """``text``, a docstring of ``obj``, with its RST made Markdown."""
    return _roles(obj, _blocks(text))


def _comment_docstring(obj: griffe.Object) -> None:
    """Give an attribute documented by ``#:`` comment lines above it (Sphinx's convention) that docstring."""
    try:
        lines = obj.module.lines
    except Exception:  # noqa: BLE001 - no source
        return
    j = (obj.lineno or 1) - 2
    text: list[str] = []
    while j >= 0 and lines[j].lstrip().startswith("#:"):
        text.insert(0, lines[j].lstrip()[2:].strip())
        j -= 1
    if text:
        obj.docstring = griffe.Docstring("\n".join(text), lineno=obj.lineno, parent=obj)


class RstToMarkdown(griffe.Extension):
    """Rewrite every docstring of a loaded package (see the module docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        seen: set[int] = set()

        def walk(obj: griffe.Object) -> None:
            if id(obj) in seen:
                return
            seen.add(id(obj))
            if obj.docstring is None and obj.is_attribute:
                _comment_docstring(obj)
            if obj.docstring is not None:
                obj.docstring.value = convert(obj, obj.docstring.value)
            for member in obj.members.values():
                if not member.is_alias:
                    walk(member)

        walk(pkg)
