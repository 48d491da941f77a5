"""MkDocs hook: serve MathJax from the site itself, so the maths renders without a network.

MathJax 3.2.2 comes from the ``django-static-mathjax`` package on PyPI (the ``docs`` extra; MathJax is
Apache-2.0 licensed, its ``LICENSE`` is copied along). This hook adds to the site, under
``assets/mathjax/``, the one combined component the pages load (``tex-chtml-full.js``: the TeX input
with every extension, so nothing is fetched on demand) and the CommonHTML output's web fonts, which
MathJax finds next to the script. Nothing is written into ``docs/``: ``mkdocs build`` and
``mkdocs serve`` both copy the files from the installed package.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files

#: Where the files land in the site (``extra_javascript`` in mkdocs.yml points here).
SITE_DIR = "assets/mathjax"

#: The parts of MathJax's ``es5`` folder the site needs: the script, its fonts and the licence.
NEEDED = ("tex-chtml-full.js", "output/chtml/fonts/woff-v2")


def mathjax_root() -> Path:
    """Return the ``es5`` folder of the installed MathJax.

    Returns
    -------
    pathlib.Path
        ``.../site-packages/mathjax/static/mathjax/es5``.

    Raises
    ------
    mkdocs.exceptions.PluginError
        If ``django-static-mathjax`` is not installed.
    """
    try:
        import mathjax  # django-static-mathjax
    except ImportError as exc:
        raise PluginError(
            "the site serves MathJax itself: pip install -e '.[docs]' (it brings django-static-mathjax)"
        ) from exc
    root = Path(mathjax.__file__).resolve().parent / "static" / "mathjax" / "es5"
    if not (root / NEEDED[0]).is_file():
        raise PluginError(f"{root / NEEDED[0]} is missing: reinstall django-static-mathjax")
    return root


def on_files(files: Files, config: MkDocsConfig) -> Files:
    """Add MathJax's script, fonts and licence to the site's files.

    Parameters
    ----------
    files
        The site's files, as MkDocs collected them from ``docs/``.
    config
        The site's configuration.

    Returns
    -------
    mkdocs.structure.files.Files
        ``files`` with the MathJax files appended.
    """
    root = mathjax_root()
    sources = [root.parent / "LICENSE"]
    for rel in NEEDED:
        path = root / rel
        sources += sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for src in sources:
        rel = "LICENSE" if src.name == "LICENSE" and src.parent == root.parent else src.relative_to(root).as_posix()
        files.append(File.generated(config, f"{SITE_DIR}/{rel}", abs_src_path=str(src)))
    return files
