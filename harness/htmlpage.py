"""The pieces of the report's static HTML page: escaping, Markdown, images and their thumbnails,
a ``harness.tablefile.Table`` as HTML, and the page around its sections (one inline style sheet, one
inline script)."""
from __future__ import annotations

import html
import os
import re

from .runs import REPO


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", str(text)).strip("-") or "x"


def esc(x) -> str:
    return html.escape(str(x), quote=True)


def md(text: str) -> str:
    import markdown
    return markdown.markdown(text, extensions=["tables"], output_format="html")


def md_inline(text: str) -> str:
    out = md(text)
    return out[3:-4] if out.startswith("<p>") and out.endswith("</p>") and out.count("<p>") == 1 else out


class Images:
    """Puts a row's pictures on the page: downscaled copies under ``folder`` (``width`` pixels
    wide) linking to the originals, or the originals themselves when ``width`` is None."""

    def __init__(self, page_dir: str, folder: str | None, width: int | None):
        self.page_dir, self.folder, self.width = page_dir, folder, width

    def rel(self, path: str) -> str:
        return os.path.relpath(path, self.page_dir).replace(os.sep, "/")

    def tag(self, path: str | None, dest: str, alt: str) -> str:
        if not path:
            return '<span class="noimg">—</span>'
        src = path
        if self.width is not None:
            src = os.path.join(self.folder, dest)
            thumbnail(path, src, self.width)
        return (f'<a href="{esc(self.rel(path))}"><img src="{esc(self.rel(src))}" alt="{esc(alt)}"></a>')


def thumbnail(src: str, dst: str, width: int) -> str:
    """``src`` (a PNG) scaled down to ``width`` pixels wide (kept as is when narrower), as PNG."""
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(src)
    spec = buf.spec()
    if spec.width > width:
        height = max(1, round(spec.height * width / spec.width))
        buf = oiio.ImageBufAlgo.resize(buf, roi=oiio.ROI(0, width, 0, height, 0, 1, 0, spec.nchannels))
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    tmp = dst + ".tmp.png"
    buf.set_write_format(oiio.UINT8)
    if not buf.write(tmp):
        raise OSError(f"cannot write {dst}: {buf.geterror()}")
    os.replace(tmp, dst)
    return dst


def display_path(path: str) -> str:
    try:
        rel = os.path.relpath(path, REPO)
    except ValueError:
        return path
    return path if rel.startswith("..") else rel


def table_html(t) -> str:
    """A ``harness.tablefile.Table`` as HTML: the paper's columns shaded beside ours."""
    from .tablefile import md_value
    head = "".join(f'<th class="{_side(c)}">{esc(c)}</th>' for c in t.columns)
    body = "".join("<tr>" + "".join(f'<td class="{_side(c)}">{esc(md_value(c, v))}</td>' for c, v in zip(t.columns, r))
                   + "</tr>" for r in t.rows)
    notes = "".join(f"<p class=\"note\">{md_inline(n)}</p>" for n in t.notes)
    return (f'<div class="table" id="t-{esc(slug(t.stem))}"><h4>{esc(t.title)}</h4>{notes}<div class="scroll">'
            f'<table class="data"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div></div>')


def _side(column: str) -> str:
    return "paper" if column.startswith("paper") else "ours" if column.startswith("ours") else ""


STYLE = """
body{font:14px/1.4 system-ui,sans-serif;margin:0 1.5em 3em;color:#1d1d1f;background:#fff}
header{position:sticky;top:0;background:#fff;border-bottom:1px solid #ddd;padding:.5em 0;z-index:2}
header h1{font-size:1.3em;margin:.2em 0}header nav a{margin-right:1em}
h2{margin-top:1.6em;border-bottom:2px solid #444}h3{margin-top:1.4em}h4{margin:1em 0 .3em}
table{border-collapse:collapse}td,th{border:1px solid #ddd;padding:2px 5px;vertical-align:middle}
th{background:#f3f3f3;position:sticky;top:0}
.cases th[data-sort]{cursor:pointer}.cases th.asc:after{content:" ▲"}.cases th.desc:after{content:" ▼"}
.cases td.pic{padding:1px}.cases img{display:block;width:var(--thumb);height:auto;image-rendering:pixelated}
.cases td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.fail td.verdict{background:#f8d0d0;color:#900;font-weight:bold}tr.pass td.verdict{color:#060}
tr.error td.verdict{background:#eee;color:#555}
.filters{margin:.6em 0}.filters label{margin-right:1em}.count{margin-left:1em}
td.paper,th.paper{background:#eef3fb}td{font-variant-numeric:tabular-nums}
.scroll{overflow-x:auto}.note{margin:.2em 0;color:#444;font-size:.92em}.meta{color:#333}
.plots{display:flex;flex-wrap:wrap;gap:1em}.plots img{max-width:100%;height:auto}figure{margin:0}
.md table{margin:.5em 0}small{color:#555}.noimg{color:#999}
"""

SCRIPT = """
(function(){
  const table=document.getElementById('cases'); if(!table) return;
  const body=table.tBodies[0], rows=Array.from(body.rows);
  const filters=Array.from(document.querySelectorAll('select[data-filter]'));
  function apply(){
    let shown=0, failing=0, errors=0;
    for(const r of rows){
      const ok=filters.every(f=>!f.value||r.dataset[f.dataset.filter]===f.value);
      r.hidden=!ok;
      if(ok){shown++; failing+=r.dataset.verdict==='FAIL'; errors+=r.dataset.verdict==='ERROR';}
    }
    document.getElementById('shown').textContent=shown;
    document.getElementById('failing').textContent=failing;
    document.getElementById('errors').textContent=errors;
  }
  filters.forEach(f=>f.addEventListener('change',apply));
  const heads=Array.from(table.tHead.rows[0].cells);
  heads.forEach((th,i)=>{ if(!th.dataset.sort) return;
    th.addEventListener('click',()=>{
      const num=th.dataset.sort==='num';
      let dir=th.classList.contains('asc')?-1:th.classList.contains('desc')?1:(th.dataset.better==='high'?-1:1);
      heads.forEach(h=>h.classList.remove('asc','desc')); th.classList.add(dir>0?'asc':'desc');
      const key=r=>num?r.cells[i].dataset.v:r.cells[i].textContent;
      rows.sort((a,b)=>{const x=key(a),y=key(b);
        if(num){ if(x===''||y==='') return (x==='')-(y===''); return dir*(parseFloat(x)-parseFloat(y)); }
        return dir*x.localeCompare(y);});
      rows.forEach(r=>body.appendChild(r));
    });});
  apply();
})();
"""


def page(title: str, sections: list[str], nav: list[tuple[str, str]], thumb: int, subtitle: str) -> str:
    links = "".join(f'<a href="#{a}">{esc(t)}</a>' for a, t in nav)
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width\"><title>{esc(title)}</title>"
            f"<link rel=\"icon\" href=\"data:,\"><style>{STYLE}:root{{--thumb:{thumb}px}}</style></head><body>"
            f"<header><h1>{esc(title)}</h1><div class=\"meta\">{subtitle}</div><nav>{links}</nav></header>"
            + "".join(sections) + f"<script>{SCRIPT}</script></body></html>\n")
