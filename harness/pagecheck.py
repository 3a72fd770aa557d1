"""A report page opened in headless Chromium (``harness.browser``): what it saw, and what is wrong."""
from __future__ import annotations

import os
from dataclasses import dataclass


def page_size(folder: str) -> int:
    """Bytes of the page and everything under its folder."""
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, files in os.walk(folder) for f in files)


@dataclass
class PageCheck:
    """What a browser saw of a report page."""
    images: int                 # <img> elements
    broken: list[str]           # their sources that did not load (naturalWidth 0)
    errors: list[str]           # console errors, exceptions, failed loads
    rows: int                   # validation rows
    failing: int                # rows whose verdict is FAIL
    could_not_run: int          # rows whose verdict is ERROR
    counters: dict              # the page's own counters: shown, total, failing, errors

    def problems(self, rows: int | None = None, failing: int | None = None) -> list[str]:
        """What is wrong, against the expected numbers of rows and failing gates (None: not checked)."""
        out = [f"image did not load: {b}" for b in self.broken] + list(self.errors)
        if rows is not None and self.rows != rows:
            out.append(f"{self.rows} validation rows on the page, {rows} in the records")
        if failing is not None and self.failing != failing:
            out.append(f"{self.failing} failing gates on the page, {failing} in the records")
        if self.counters.get("total") != self.rows or self.counters.get("failing") != self.failing:
            out.append(f"the page's counters {self.counters} disagree with its {self.rows} rows, {self.failing} failing")
        return out


CHECK_JS = """(() => {
  const rows = [...document.querySelectorAll('#cases tbody tr')];
  const num = id => { const e = document.getElementById(id); return e ? parseInt(e.textContent) : null; };
  return {images: document.images.length,
          broken: [...document.images].filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src),
          rows: rows.length, failing: rows.filter(r => r.dataset.verdict === 'FAIL').length,
          could_not_run: rows.filter(r => r.dataset.verdict === 'ERROR').length,
          counters: {shown: num('shown'), total: num('total'), failing: num('failing'), errors: num('errors')}};
})()"""

PICTURED_JS = """(() => {
  const t = document.getElementById('cases'), r = document.getElementById('pictured');
  if (!t || !r) return null;
  r.hidden = false;
  t.tBodies[0].insertBefore(r, t.tBodies[0].firstChild);  // the header, then the pictured row
  window.scrollTo(0, 0);
  const a = t.tHead.getBoundingClientRect(), b = r.getBoundingClientRect();
  return {x: a.left + window.scrollX, y: a.top + window.scrollY, width: a.width, height: b.bottom - a.top};
})()"""


def check_page(path: str, screenshot: str | None = None, row_picture: str | None = None) -> PageCheck:
    """Open a report page in headless Chromium (``harness.browser``) and say what it saw; save the
    top of the page as ``screenshot`` and the table's header above its pictured row (the largest
    mean FLIP) as ``row_picture``."""
    from .browser import Browser
    with Browser() as b:
        pg = b.open(path)
        seen = pg.evaluate(CHECK_JS)
        if screenshot:
            pg.screenshot(screenshot, full_page=False)
        if row_picture:
            clip = pg.evaluate(PICTURED_JS)  # reorders the rows: last thing done on this page
            if clip:
                pg.screenshot(row_picture, full_page=True, clip=clip)
        errors = pg.errors
    return PageCheck(seen["images"], seen["broken"], errors, seen["rows"], seen["failing"], seen["could_not_run"],
                     seen["counters"])
