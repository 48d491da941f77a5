// MathJax 3 for pymdownx.arithmatex (generic mode): typeset only the spans and divs arithmatex marks.
// The script itself is served from the site (assets/mathjax/, copied by docs/hooks/offline_assets.py).
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"]],
    displayMath: [["\\[", "\\]"]],
    processEscapes: true,
    processEnvironments: true,
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex",
    // nothing is fetched on demand: speech and the explorer would load more of MathJax
    menuOptions: { settings: { explorer: false, assistiveMml: true } },
  },
};

// Material's instant navigation replaces the page without reloading: typeset again.
if (typeof document$ !== "undefined") {
  document$.subscribe(() => {
    if (window.MathJax && MathJax.typesetPromise) {
      MathJax.startup.output.clearCache();
      MathJax.typesetClear();
      MathJax.texReset();
      MathJax.typesetPromise();
    }
  });
}
