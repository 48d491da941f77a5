// MathJax 3 for pymdownx.arithmatex (generic mode): typeset only the spans and divs arithmatex marks.
// The script itself is served from the site (assets/mathjax/, copied by docs/hooks/offline_assets.py).
// The site does not use Material's instant navigation, so MathJax typesets each page once, on load;
// with navigation.instant, re-typeset on Material's document$ (but not on its first emission, which
// races MathJax's own first typeset and leaves the formulas without their glyphs).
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
