"""The HTML report of a run: its artifacts read into a plain context (:mod:`.collect`), line
plots as figure specs drawn in the page by a small inline script (:mod:`.figures`), and one
self-contained page rendered from a Jinja2 template (:mod:`.render`). Reads and presents;
estimates nothing.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "collect": ["collect_run", "find_artifacts"],
        "render": ["render_report"],
    },
)
