//! The report page: one HTML file with its figures embedded as `data:` URLs and its style
//! inline, so it opens offline, mails as one attachment and outlives the folder it came from.

use base64::Engine;
use std::fmt::Write;

/// Text made safe to put between tags or in an attribute.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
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

/// A page being written: a title, then sections of paragraphs, tables and figures.
#[derive(Debug, Default)]
pub struct Page {
    body: String,
    figures: usize,
}

const STYLE: &str = "body{font-family:sans-serif;margin:24px;max-width:1440px;color:#222}\
table{border-collapse:collapse;margin:8px 0 16px}\
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right;font-size:13px}\
th{background:#f2f2f2}td.l,th.l{text-align:left}\
figure{margin:12px 0 28px}figure img{max-width:100%;border:1px solid #ddd}\
figcaption{font-size:13px;color:#555}p.note{font-size:13px;color:#555}";

impl Page {
    /// A heading (`level` 1 to 3), with an anchor `id` if given.
    pub fn heading(&mut self, level: u8, text: &str, id: Option<&str>) {
        let level = level.clamp(1, 3);
        let id = id.map_or(String::new(), |id| format!(" id=\"{}\"", escape(id)));
        let _ = writeln!(self.body, "<h{level}{id}>{}</h{level}>", escape(text));
    }

    /// A paragraph of plain text.
    pub fn paragraph(&mut self, text: &str) {
        let _ = writeln!(self.body, "<p>{}</p>", escape(text));
    }

    /// A smaller, greyer paragraph (what a table's columns mean).
    pub fn note(&mut self, text: &str) {
        let _ = writeln!(self.body, "<p class=\"note\">{}</p>", escape(text));
    }

    /// A table: the first `left` columns left-aligned (names), the rest right (numbers); a
    /// cell may link to an anchor on the page (`Some(anchor)`).
    pub fn table(&mut self, header: &[&str], rows: &[Vec<(String, Option<String>)>], left: usize) {
        let class = |i: usize| if i < left { " class=\"l\"" } else { "" };
        self.body.push_str("<table><tr>");
        for (i, h) in header.iter().enumerate() {
            let _ = write!(self.body, "<th{}>{}</th>", class(i), escape(h));
        }
        self.body.push_str("</tr>\n");
        for row in rows {
            self.body.push_str("<tr>");
            for (i, (text, link)) in row.iter().enumerate() {
                let text = escape(text);
                let cell = match link {
                    Some(anchor) => format!("<a href=\"#{}\">{text}</a>", escape(anchor)),
                    None => text,
                };
                let _ = write!(self.body, "<td{}>{cell}</td>", class(i));
            }
            self.body.push_str("</tr>\n");
        }
        self.body.push_str("</table>\n");
    }

    /// A figure: `png` embedded, with `caption` below and as the image's alternative text.
    pub fn figure(&mut self, png: &[u8], caption: &str, id: Option<&str>) {
        self.figures += 1;
        let data = base64::engine::general_purpose::STANDARD.encode(png);
        let id = id.map_or(String::new(), |id| format!(" id=\"{}\"", escape(id)));
        let caption = escape(caption);
        let _ = writeln!(
            self.body,
            "<figure{id}><img src=\"data:image/png;base64,{data}\" alt=\"{caption}\"><figcaption>{caption}</figcaption></figure>"
        );
    }

    /// Figures added so far.
    pub fn figures(&self) -> usize {
        self.figures
    }

    /// The whole document, titled `title`.
    pub fn finish(self, title: &str) -> String {
        format!(
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n{}</body>\n</html>\n",
            escape(title),
            self.body
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_everywhere_it_goes() {
        assert_eq!(
            escape(r#"<a href="x">&'"#),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
        let mut p = Page::default();
        p.heading(2, "d01 <s01>", Some("t\"1"));
        p.table(&["trial"], &[vec![("a&b".into(), Some("x".into()))]], 1);
        let html = p.finish("c & d");
        assert!(html.contains("<title>c &amp; d</title>"));
        assert!(html.contains("<h2 id=\"t&quot;1\">d01 &lt;s01&gt;</h2>"));
        assert!(html.contains("<td class=\"l\"><a href=\"#x\">a&amp;b</a></td>"));
    }

    #[test]
    fn figures_are_embedded_as_data_urls_and_counted() {
        let mut p = Page::default();
        p.figure(b"\x89PNG", "a figure", None);
        p.figure(b"abc", "another", Some("f2"));
        assert_eq!(p.figures(), 2);
        let html = p.finish("t");
        assert!(html.contains("src=\"data:image/png;base64,iVBORw==\" alt=\"a figure\""));
        assert!(html.contains("<figure id=\"f2\"><img src=\"data:image/png;base64,YWJj\""));
        assert!(html.ends_with("</html>\n"));
    }
}
