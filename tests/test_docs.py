"""The documentation runs, builds offline, fits the screen, and documents every public name.

- Every ```python block of the tutorial, theory, your-robot and tuning pages runs: each page's blocks are exec'd in
  order in one namespace (as a reader would paste them), in a temporary working directory with
  matplotlib's Agg backend. A block followed directly by a ```text title="Output" block must print
  exactly that text, so a page that drifts from the code fails.
- The site builds with ``mkdocs build --strict``, and the built HTML references no external script,
  style sheet, font or image (MathJax is served from the site: docs/hooks/offline_assets.py), leaves no
  raw TeX outside the maths MathJax renders, and has no table wider than 7 columns, no code line
  longer than 100 characters, and one title per API page.
- Every public function and class (each module's ``__all__``) has Parameters and Returns sections
  (Attributes for data classes) that griffe parses into clean tables; `INCOMPLETE` lists, module by
  module, the names whose docstrings are still to be finished, and fails once one of them is done.
"""

from __future__ import annotations

import contextlib
import html
import importlib.util
import io
import itertools
import os
import pkgutil
import re
import subprocess
import sys
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

#: A fenced block: ```lang attributes, body, closing ```, each fence at the start of a line.
FENCE = re.compile(r"^```(?P<lang>[\w-]*)(?P<attrs>[^\n]*)\n(?P<body>.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def python_blocks(path: Path) -> list[tuple[int, str, str | None]]:
    """``(line, code, expected output or None)`` for each ```python block of a Markdown file."""
    text = path.read_text(encoding="utf-8")
    fences = list(FENCE.finditer(text))
    out = []
    for i, m in enumerate(fences):
        if m.group("lang") != "python":
            continue
        expected = None
        nxt = fences[i + 1] if i + 1 < len(fences) else None
        if (
            nxt is not None
            and nxt.group("lang") == "text"
            and 'title="Output"' in nxt.group("attrs")
            and not text[m.end() : nxt.start()].strip()
        ):
            expected = nxt.group("body")
        out.append((text.count("\n", 0, m.start()) + 1, m.group("body"), expected))
    return out


def _normalise(text: str) -> str:
    return "\n".join(line.rstrip() for line in text.strip("\n").splitlines())


def run_page(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> int:
    """Exec a page's ```python blocks in order in one namespace; return how many ran."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    monkeypatch.chdir(tmp_path)
    path = DOCS / name
    blocks = python_blocks(path)
    namespace: dict[str, object] = {"__name__": f"docs.{path.stem}"}
    try:
        for line, code, expected in blocks:
            buffer = io.StringIO()
            with contextlib.redirect_stdout(buffer):
                exec(compile(code, f"{path.relative_to(ROOT)}:{line}", "exec"), namespace)
            if expected is not None:
                got, want = _normalise(buffer.getvalue()), _normalise(expected)
                assert got == want, (
                    f"{path.name}, block at line {line}: printed output differs from the page's Output block\n"
                    f"--- page\n{want}\n--- got\n{got}"
                )
    finally:
        plt.close("all")
    return len(blocks)


def test_fence_regex_finds_blocks_and_outputs() -> None:
    page = DOCS / "tutorial.md"
    blocks = python_blocks(page)
    assert len(blocks) >= 8
    assert any(expected is not None for _, _, expected in blocks)


def test_tutorial_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert run_page("tutorial.md", tmp_path, monkeypatch) >= 8
    assert (tmp_path / "error_slow_10ms.png").is_file()


def test_theory_checks_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert run_page("theory.md", tmp_path, monkeypatch) >= 1


@pytest.mark.parametrize("page", ["your-robot.md", "tuning.md", "tracking.md"])
def test_how_to_pages_run(page: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert run_page(page, tmp_path, monkeypatch) >= 1


def test_tuning_page_covers_every_status() -> None:
    """The status table names every `StepStatus` and the trace's own statuses."""
    from qpservo.solvers import StepStatus

    rows = set(re.findall(r"^\| `(\w+)` \|", (DOCS / "tuning.md").read_text(encoding="utf-8"), re.MULTILINE))
    wanted = {s.value for s in StepStatus} | {"overrun", "predicted", "lost"}
    assert wanted <= rows, f"docs/tuning.md's status table lacks {sorted(wanted - rows)}"


def test_api_pages_cover_every_public_module() -> None:
    """One page per public module, docs/api/MODULE.md, in the nav."""
    import qpservo

    public = {m.name for m in pkgutil.iter_modules(qpservo.__path__) if not m.name.startswith("_")}
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    for name in sorted(public):
        page = DOCS / "api" / f"{name}.md"
        assert page.is_file(), f"qpservo.{name} has no API page: write docs/api/{name}.md ('::: qpservo.{name}')"
        assert re.search(rf"^::: qpservo\.{name}$", page.read_text(encoding="utf-8"), re.MULTILINE), page
        assert f"api/{name}.md" in nav, f"mkdocs.yml's nav has no entry for api/{name}.md"


def test_figures_exist_and_are_small() -> None:
    """The figures of the pages this file tests are generated by docs/make_figures.py and stay small."""
    referenced = set()
    for name in ("index.md", "tutorial.md", "theory.md"):
        referenced |= set(re.findall(r"\]\((figures/[^)\s]+)\)", (DOCS / name).read_text(encoding="utf-8")))
    assert referenced, "no page shows a generated figure"
    for rel in sorted(referenced):
        if rel.startswith("figures/animations/"):
            continue  # test_animations_are_in_the_docs_and_small
        assert rel.startswith("figures/tutorial/"), f"{rel}: docs/make_figures.py writes to figures/tutorial/"
        fig = DOCS / rel
        assert fig.is_file(), f"{rel} is missing: run `python docs/make_figures.py`"
        assert fig.stat().st_size <= 150_000, f"{rel} is {fig.stat().st_size} bytes (> 150 KB)"


def test_animations_are_in_the_docs_and_small() -> None:
    """The servo's GIFs are shown on the home and Benchmarks pages, each at most 3 MB."""
    shown: dict[str, set[str]] = {}
    for page in sorted(DOCS.glob("*.md")):
        for rel in re.findall(r"\]\((figures/animations/[^)\s]+\.gif)\)", page.read_text(encoding="utf-8")):
            shown.setdefault(rel, set()).add(page.name)
    pages_with_gifs = set().union(*shown.values()) if shown else set()
    assert {"index.md", "benchmarks.md"} <= pages_with_gifs, f"pages showing an animation: {sorted(pages_with_gifs)}"
    for rel in sorted(shown):
        gif = DOCS / rel
        assert gif.is_file(), f"{rel} is missing: run `python docs/make_figures.py --only animations`"
        assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a"), f"{rel} is not a GIF"
        assert gif.stat().st_size <= 3_000_000, f"{rel} is {gif.stat().st_size / 1e6:.2f} MB (> 3 MB)"


# ----------------------------------------------------------------------------- the built site


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site, built once with ``mkdocs build --strict``."""
    for module in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python", "mathjax"):
        if importlib.util.find_spec(module.split(".")[0]) is None or (
            "." in module and importlib.util.find_spec(module) is None
        ):
            pytest.skip(f"{module} is not installed (pip install -e '.[docs]'); the site build is not checked")
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "-d", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    return out


def pages(site: Path) -> Iterator[tuple[str, str]]:
    """``(page, html)`` for every page of the built site (the 404 page included)."""
    for path in sorted(site.rglob("*.html")):
        yield path.relative_to(site).as_posix(), path.read_text(encoding="utf-8")


class PageParser(HTMLParser):
    """What the layout tests look at in one page.

    Attributes
    ----------
    resources
        ``(tag, url)`` of every script, style sheet, icon, font and image the page loads.
    prose
        The page's text outside code, maths, scripts and styles.
    inline_code
        The text of inline ``<code>`` (not in ``<pre>``).
    styles
        The text of inline ``<style>`` elements.
    code_lines
        Every line of every ``<pre>`` block, as shown.
    tables
        The number of columns of each table.
    headings
        ``(level, id, text)`` of each heading.
    """

    SKIP = frozenset({"code", "pre", "script", "style"})

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.resources: list[tuple[str, str]] = []
        self.prose: list[str] = []
        self.inline_code: list[str] = []
        self.styles: list[str] = []
        self.code_lines: list[str] = []
        self.tables: list[int] = []
        self.headings: list[tuple[int, str, str]] = []
        self._skip: list[str] = []  # open tags whose text is not prose
        self._maths = 0  # depth inside an arithmatex element
        self._stack: list[bool] = []  # for each open span/div: is it arithmatex?
        self._pre: list[str] | None = None
        self._row = 0
        self._heading: tuple[int, str, list[str]] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "script" and a.get("src"):
            self.resources.append((tag, a["src"]))
        if tag == "link" and a.get("href") and set(a.get("rel", "").split()) & {"stylesheet", "preload", "icon"}:
            self.resources.append((tag, a["href"]))
        if tag in ("img", "source") and (a.get("src") or a.get("srcset")):
            self.resources.append((tag, a.get("src") or a["srcset"]))
        if tag in ("span", "div"):
            is_maths = "arithmatex" in a.get("class", "").split()
            self._stack.append(is_maths)
            self._maths += is_maths
        if tag in self.SKIP:
            self._skip.append(tag)
        if tag == "pre":
            self._pre = []
        if tag == "table":
            self.tables.append(0)
        if tag == "tr":
            self._row = 0
        if tag in ("td", "th") and self.tables:
            self._row += int(a.get("colspan") or 1)
            self.tables[-1] = max(self.tables[-1], self._row)
        if re.fullmatch(r"h[1-6]", tag):
            self._heading = (int(tag[1]), a.get("id", ""), [])

    def handle_endtag(self, tag: str) -> None:
        if tag in ("span", "div") and self._stack:
            self._maths -= self._stack.pop()
        if self._skip and self._skip[-1] == tag:
            self._skip.pop()
        if tag == "pre" and self._pre is not None:
            self.code_lines += "".join(self._pre).strip("\n").splitlines()
            self._pre = None
        if self._heading is not None and tag == f"h{self._heading[0]}":
            level, ident, text = self._heading
            self.headings.append((level, ident, " ".join("".join(text).split()).rstrip("¶").strip()))
            self._heading = None

    def handle_data(self, data: str) -> None:
        if self._pre is not None:
            self._pre.append(data)
        if self._heading is not None:
            self._heading[2].append(data)
        if self._skip and self._skip[-1] == "style":
            self.styles.append(data)
        elif self._skip == ["code"] and not self._maths:
            self.inline_code.append(data)
        elif not self._skip and not self._maths:
            self.prose.append(data)


def parse(text: str) -> PageParser:
    parser = PageParser()
    parser.feed(text)
    parser.close()
    return parser


#: A URL that leaves the site: a scheme (http:, https:, ...) or a protocol-relative //host.
EXTERNAL = re.compile(r"^(?:[a-z][a-z0-9+.-]*:|//)", re.IGNORECASE)
CSS_URL = re.compile(r"""url\(\s*['"]?([^'")]+)|@import\s+['"]([^'"]+)""")


def test_mkdocs_build_strict(site: Path) -> None:
    assert (site / "tutorial" / "index.html").is_file()
    assert (site / "api" / "camera" / "index.html").is_file()
    assert (site / "assets" / "mathjax" / "tex-chtml-full.js").is_file()
    fonts = list((site / "assets" / "mathjax" / "output" / "chtml" / "fonts" / "woff-v2").glob("*.woff"))
    assert len(fonts) >= 20, "MathJax's CommonHTML fonts are not in the site"


def test_generated_results_are_not_pages(site: Path) -> None:
    """docs/results/ and the figures' Markdown are included where a page includes them, not built alone."""
    built = [rel for rel, _ in pages(site) if rel.startswith(("results/", "figures/"))]
    assert not built, f"generated Markdown built as pages of their own: {built}"


def test_site_loads_nothing_from_the_network(site: Path) -> None:
    """No external script, style sheet, font or image: the site works behind a firewall."""
    bad = []
    for rel, text in pages(site):
        page = parse(text)
        urls = [f"<{tag}> {url}" for tag, url in page.resources]
        urls += [f"<style> {u}" for css in page.styles for m in CSS_URL.finditer(css) for u in m.groups() if u]
        bad += [f"{rel}: {u}" for u in urls if EXTERNAL.match(u.split(" ", 1)[1]) and "data:" not in u]
        if "arithmatex" in text:
            scripts = [url for tag, url in page.resources if tag == "script"]
            assert any(u.endswith("assets/mathjax/tex-chtml-full.js") for u in scripts), f"{rel}: no local MathJax"
    for css in sorted(site.rglob("*.css")):
        for m in CSS_URL.finditer(css.read_text(encoding="utf-8")):
            url = next(u for u in m.groups() if u)
            if EXTERNAL.match(url) and not url.startswith("data:"):
                bad.append(f"{css.relative_to(site)}: url({url})")
    assert not bad, "the site fetches from the network:\n" + "\n".join(bad)


#: TeX that MathJax did not get to render: delimiters, commands, and Markdown's escaped bars.
RAW_TEX = re.compile(r"\\[(\[]|\\[)\]]|\$\$|\\(?:frac|begin|mathbf|boldsymbol|lVert|rVert|tfrac|dfrac)\b|\\\|")


def test_no_raw_tex_outside_rendered_maths(site: Path) -> None:
    """Every ``\\(``, ``\\[`` or TeX command is inside an arithmatex element, which MathJax typesets."""
    bad = []
    for rel, text in pages(site):
        page = parse(text)
        prose = "".join(page.prose)
        bad += [f"{rel}: ...{prose[max(0, m.start() - 40) : m.end() + 40]!r}..." for m in RAW_TEX.finditer(prose)]
        # a table cell's `\|` keeps its backslash inside code: write the bar another way
        bad += [f"{rel}: `{code}`" for code in page.inline_code if "\\|" in code]
    assert not bad, "raw TeX or backslashes left in the text:\n" + "\n".join(bad)


def test_tables_fit_the_page(site: Path) -> None:
    """No table of more than 7 columns: at 1280 px they scroll and hide their last columns."""
    wide = [f"{rel}: {n} columns" for rel, text in pages(site) for n in parse(text).tables if n > 7]
    assert not wide, "tables wider than 7 columns (split or transpose them):\n" + "\n".join(wide)


def test_code_lines_fit_the_page(site: Path) -> None:
    """No line of a code block (a page's or an API signature's) is longer than 100 characters."""
    long = [
        f"{rel}: {len(line)} characters: {line[:60]}..."
        for rel, text in pages(site)
        for line in parse(text).code_lines
        if len(html.unescape(line)) > 100
    ]
    assert not long, "code lines over 100 characters (wrap them):\n" + "\n".join(long)


def test_api_pages_have_one_title(site: Path) -> None:
    """Each API page's title is its module, once; no heading anywhere repeats the one just above it."""
    for rel, text in pages(site):
        headings = parse(text).headings
        if rel.startswith("api/") and rel != "api/index.html":
            titles = [ident for level, ident, _ in headings if level == 1]
            assert titles == ["qpservo." + rel.split("/")[1]], f"{rel}: h1 headings {titles}"

        def name(text: str) -> str:
            return text.rsplit(".", 1)[-1].strip().lower()

        doubled = [(a[2], b[2]) for a, b in itertools.pairwise(headings) if a[0] == b[0] and name(a[2]) == name(b[2])]
        assert not doubled, f"{rel}: doubled headings {doubled}"


# ----------------------------------------------------------------------------- docstrings

#: Public names whose docstrings are still to be finished, by file, with what they lack: the modules
#: that were being edited elsewhere when this test was written. The test fails on a problem not listed
#: here, and on a name listed here that is complete now (delete its line, and the file's entry once
#: empty). Missing: a section; broken: a table row whose type holds prose, backticks, a shape or half
#: a sentence (write ``name : type`` on one line, and the description, starting with the shape, indented
#: below it: ``T : ndarray`` then ``(4, 4) world-from-camera transform [m].``).
INCOMPLETE: dict[str, dict[str, str]] = {}


#: How a return or parameter type reads when the docstring's prose has leaked into it: backticks,
#: a sentence's full stop, or many words (a description continued on an unindented line).
def _broken_type(annotation: object) -> bool:
    text = str(annotation or "")
    # "ndarray, shape (4, 4)" parses as the tuple (ndarray, shape(4, 4)): put the shape in the description
    return "``" in text or ", shape" in text or text.rstrip().endswith(".") or len(text.split()) > 8


def _public_objects() -> dict[str, tuple[str, object]]:
    """``{path: (public name, griffe object)}`` for every name in a public module's ``__all__``."""
    griffe = pytest.importorskip("griffe")
    package = griffe.load("qpservo", search_paths=[str(ROOT)], docstring_parser="numpy")
    found: dict[str, tuple[str, object]] = {}

    def walk(module: griffe.Module) -> None:
        if any(part.startswith("_") for part in module.path.split(".")[1:]):
            return
        for sub in module.modules.values():
            walk(sub)  # submodules first: a name is reported under the module that defines it
        for name in sorted(module.exports or ()):
            member = module.members.get(name)
            if member is None or name.startswith("__"):
                continue
            target = member.final_target if member.is_alias else member
            # the defining module's name, unless that module is private (then the exporting one's)
            private = any(part.startswith("_") for part in target.path.split(".")[1:])
            found.setdefault(target.path, (f"{module.path}.{name}" if private else target.path, target))

    walk(package)
    return found


def _section_kinds(docstring: object) -> set[str]:
    return {section.kind.value for section in docstring.parsed} if docstring is not None else set()


def _documented(docstrings: list[object], kinds: tuple[str, ...]) -> set[str]:
    return {
        name.strip()
        for docstring in docstrings
        if docstring is not None
        for section in docstring.parsed
        if section.kind.value in kinds
        for item in section.value
        for name in item.name.split(",")
    }


def _table_rows(docstring: object) -> list[tuple[str, object]]:
    rows = []
    for section in docstring.parsed if docstring is not None else ():
        if section.kind.value in ("parameters", "other parameters", "returns", "yields", "attributes"):
            rows += [(section.kind.value, item) for item in section.value]
    return rows


def _arguments(function: object) -> list[str]:
    return [
        p.name
        for p in function.parameters
        if p.name not in ("self", "cls") and p.kind.value not in ("variadic positional", "variadic keyword")
    ]


def _function_problems(function: object, docstrings: list[object] | None = None) -> list[str]:
    docstrings = docstrings if docstrings is not None else [function.docstring]
    if all(d is None for d in docstrings):
        return ["no docstring"]
    kinds = set().union(*(_section_kinds(d) for d in docstrings))
    problems = []
    arguments = _arguments(function)
    if arguments:
        if "parameters" not in kinds:
            problems.append("no Parameters")
        else:
            missing = [a for a in arguments if a not in _documented(docstrings, ("parameters", "other parameters"))]
            if missing:
                problems.append(f"Parameters lacks {', '.join(missing)}")
    returns = str(function.returns) if function.returns is not None else "None"
    is_property = "property" in function.labels
    if function.name != "__init__" and not is_property and returns != "None" and not kinds & {"returns", "yields"}:
        problems.append("no Returns")
    for kind, item in (row for d in docstrings for row in _table_rows(d)):
        if _broken_type(item.annotation):
            problems.append(f"broken {kind.title()} row {str(item.annotation)[:40]!r}")
    return problems


def _data_class(cls: object) -> bool:
    bases = [str(b) for b in cls.bases]
    return "dataclass" in cls.labels or any(b.endswith(("NamedTuple", "Enum", "StrEnum", "IntEnum")) for b in bases)


def _class_problems(cls: object) -> dict[str, list[str]]:
    """Problems of a class (under ``""``) and of each of its public methods (under the method's name)."""
    out: dict[str, list[str]] = {}
    if cls.docstring is None:
        out[""] = ["no docstring"]
    else:
        init = cls.members.get("__init__")
        init = init if init is not None and not init.is_alias else None
        docstrings = [cls.docstring] + ([init.docstring] if init is not None and init.docstring else [])
        kinds = set().union(*(_section_kinds(d) for d in docstrings))
        problems = []
        arguments = _arguments(init) if init is not None else []
        if _data_class(cls):
            if not kinds & {"attributes", "parameters"}:
                problems.append("no Attributes")
        elif arguments and "parameters" not in kinds:
            problems.append("no Parameters")
        if kinds & {"attributes", "parameters"}:
            documented = _documented(docstrings, ("parameters", "other parameters", "attributes"))
            missing = [a for a in arguments if a not in documented]
            if missing:
                problems.append(f"lacks {', '.join(missing)}")
        problems += [
            f"broken {kind.title()} row {str(item.annotation)[:40]!r}"
            for d in docstrings
            for kind, item in _table_rows(d)
            if _broken_type(item.annotation)
        ]
        if problems:
            out[""] = problems
    for name, member in cls.members.items():
        if name.startswith("_") or member.is_alias or not member.is_function:
            continue
        problems = _function_problems(member)
        if problems:
            out[name] = problems
    return out


def docstring_problems() -> dict[str, dict[str, str]]:
    """``{file: {public name: problems}}`` for every public name whose docstring is not complete."""
    out: dict[str, dict[str, str]] = {}
    for name, obj in _public_objects().values():
        if obj.is_function:
            found = {name: _function_problems(obj)}
        elif obj.is_class:
            found = {f"{name}.{m}" if m else name: p for m, p in _class_problems(obj).items()}
        elif obj.is_attribute:
            found = {name: [] if obj.docstring is not None else ["no docstring"]}
        else:
            continue
        rel = Path(obj.filepath).resolve().relative_to(ROOT).as_posix()
        for key, problems in found.items():
            if problems:
                out.setdefault(rel, {})[key] = "; ".join(problems)
    return out


def test_public_names_have_parameters_and_returns() -> None:
    """Every public function and class documents its parameters and what it returns, as clean tables."""
    problems = docstring_problems()
    new = [
        f"{name} ({rel}): {what}"
        for rel, names in sorted(problems.items())
        for name, what in sorted(names.items())
        if name not in INCOMPLETE.get(rel, {})
    ]
    public = {name for name, _ in _public_objects().values()}
    fixed = [
        f"{name} ({rel})"
        for rel, names in sorted(INCOMPLETE.items())
        if (ROOT / rel).is_file()  # a module not written yet (or not committed) is not checked
        for name in sorted(names)
        if name not in problems.get(rel, {}) and (name in public or name.rsplit(".", 1)[0] in public)
    ]
    assert not new, "public names whose docstrings lack a section or have a broken table:\n" + "\n".join(new)
    assert not fixed, "these docstrings are complete now: remove them from INCOMPLETE:\n" + "\n".join(fixed)
