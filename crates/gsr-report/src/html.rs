//! A small builder for self-contained HTML pages: figures are embedded as
//! `data:` URIs and the only script (sorting tables by a column) is inline,
//! so a page opens offline and can be mailed as one file.

use base64::Engine as _;

use crate::canvas::Figure;

/// Escapes text for HTML content and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1240px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:14px}\
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}\
th{background:#f2f2f2}th.sort{cursor:pointer}td:first-child,th:first-child{text-align:left}\
figure{margin:1.5em 0}figcaption{color:#555;font-size:14px}img{max-width:100%}\
code{background:#f4f4f4;padding:0 3px}";

/// Sorts a table by the clicked header (numbers numerically).
const SORT_SCRIPT: &str = "document.querySelectorAll('th.sort').forEach(function(th){\
th.addEventListener('click',function(){var t=th.closest('table'),b=t.tBodies[0],i=th.cellIndex,\
d=th.dataset.dir==='asc'?'desc':'asc';th.dataset.dir=d;\
var rows=Array.prototype.slice.call(b.rows);rows.sort(function(x,y){\
var a=x.cells[i].textContent,c=y.cells[i].textContent,n=parseFloat(a)-parseFloat(c);\
var r=isNaN(n)?a.localeCompare(c):n;return d==='asc'?r:-r;});\
rows.forEach(function(r){b.appendChild(r);});});});";

/// An HTML page under construction.
#[derive(Debug, Clone, Default)]
pub struct Page {
    title: String,
    body: String,
    sortable: bool,
}

impl Page {
    /// A page with `title` as its title and first heading.
    pub fn new(title: &str) -> Self {
        Self {
            title: title.to_string(),
            body: format!("<h1>{}</h1>\n", escape(title)),
            sortable: false,
        }
    }

    /// A section heading.
    pub fn heading(&mut self, text: &str) -> &mut Self {
        self.body.push_str(&format!("<h2>{}</h2>\n", escape(text)));
        self
    }

    /// A paragraph of plain text.
    pub fn paragraph(&mut self, text: &str) -> &mut Self {
        self.body.push_str(&format!("<p>{}</p>\n", escape(text)));
        self
    }

    /// A figure, embedded, with its caption.
    pub fn figure(&mut self, figure: &Figure) -> &mut Self {
        let data = base64::engine::general_purpose::STANDARD.encode(&figure.png);
        self.body.push_str(&format!(
            "<figure><img src=\"data:image/png;base64,{data}\" alt=\"{alt}\"><figcaption>{alt} (<code>{name}</code>)</figcaption></figure>\n",
            alt = escape(&figure.caption),
            name = escape(&figure.name)
        ));
        self
    }

    /// A table; with `sortable`, clicking a header sorts by that column.
    pub fn table(&mut self, header: &[&str], rows: &[Vec<String>], sortable: bool) -> &mut Self {
        self.sortable |= sortable;
        let class = if sortable { " class=\"sort\"" } else { "" };
        self.body.push_str("<table><thead><tr>");
        for h in header {
            self.body
                .push_str(&format!("<th{class}>{}</th>", escape(h)));
        }
        self.body.push_str("</tr></thead><tbody>\n");
        for row in rows {
            self.body.push_str("<tr>");
            for cell in row {
                self.body.push_str(&format!("<td>{}</td>", escape(cell)));
            }
            self.body.push_str("</tr>\n");
        }
        self.body.push_str("</tbody></table>\n");
        self
    }

    /// The finished document.
    pub fn finish(&self) -> String {
        let script = if self.sortable {
            format!("<script>{SORT_SCRIPT}</script>\n")
        } else {
            String::new()
        };
        format!(
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head>\n<body>\n{}{script}</body></html>\n",
            escape(&self.title),
            self.body
        )
    }
}

/// The rows of a table as markdown (for the `.md` beside a page): a header
/// line, the separator, one line per row.
pub fn markdown_table<H: AsRef<str>>(header: &[H], rows: &[Vec<String>]) -> String {
    let line = |cells: Vec<&str>| format!("| {} |\n", cells.join(" | "));
    let mut md = line(header.iter().map(AsRef::as_ref).collect());
    md.push_str(&format!("|{}\n", "---|".repeat(header.len())));
    for row in rows {
        md.push_str(&line(row.iter().map(String::as_str).collect()));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_tables_have_a_header_separator_and_rows() {
        let md = markdown_table(&["k", "v"], &[vec!["a".into(), "1".into()]]);
        assert_eq!(md, "| k | v |\n|---|---|\n| a | 1 |\n");
    }

    #[test]
    fn text_is_escaped_and_the_page_is_self_contained() {
        let mut page = Page::new("a <b> & c");
        page.paragraph("x < y")
            .table(&["k", "v"], &[vec!["\"q\"".into(), "1".into()]], true);
        let html = page.finish();
        assert!(html.contains("<h1>a &lt;b&gt; &amp; c</h1>"));
        assert!(html.contains("<p>x &lt; y</p>"));
        assert!(html.contains("<td>&quot;q&quot;</td>"));
        assert!(
            html.contains("<script>"),
            "sortable tables get the inline script"
        );
        assert!(!html.contains("http"), "nothing is fetched");
    }
}
