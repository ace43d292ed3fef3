//! A minimal document model rendered to both HTML and Markdown, so the two
//! report formats always say the same thing.

/// A block of the report.
#[derive(Debug, Clone)]
pub enum Block {
    Heading(u8, String),
    Paragraph(String),
    /// Header row and body rows (cells are plain text).
    Table(Vec<String>, Vec<Vec<String>>),
    /// A figure file (relative path), with a caption.
    Figure(String, String),
    /// Preformatted text (keys, command lines).
    Code(String),
}

/// An ordered list of blocks with a title.
#[derive(Debug, Clone, Default)]
pub struct Document {
    pub title: String,
    pub blocks: Vec<Block>,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

impl Document {
    pub fn new(title: &str) -> Self {
        Document { title: title.to_string(), blocks: vec![] }
    }
    pub fn h(&mut self, level: u8, text: &str) {
        self.blocks.push(Block::Heading(level, text.to_string()));
    }
    pub fn p(&mut self, text: &str) {
        self.blocks.push(Block::Paragraph(text.to_string()));
    }
    pub fn table(&mut self, header: Vec<String>, rows: Vec<Vec<String>>) {
        self.blocks.push(Block::Table(header, rows));
    }
    pub fn figure(&mut self, file: &str, caption: &str) {
        self.blocks.push(Block::Figure(file.to_string(), caption.to_string()));
    }
    pub fn code(&mut self, text: &str) {
        self.blocks.push(Block::Code(text.to_string()));
    }

    /// Standalone HTML page (figures referenced by relative path).
    pub fn to_html(&self) -> String {
        let mut s = format!(
            "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{t}</title>\n<style>body{{font-family:sans-serif;max-width:1240px;margin:2em auto;padding:0 1em;}}table{{border-collapse:collapse;margin:1em 0;}}td,th{{border:1px solid #bbb;padding:2px 8px;text-align:right;}}td{{white-space:nowrap;}}th{{background:#eee;}}td:first-child{{text-align:left;}}figure{{display:inline-block;vertical-align:top;max-width:100%;margin:1em 2em 1em 0;}}figcaption{{font-size:0.9em;}}img{{max-width:100%;height:auto;}}pre{{background:#f6f6f6;padding:6px;overflow-x:auto;}}</style></head><body>\n<h1>{t}</h1>\n",
            t = esc(&self.title)
        );
        for b in &self.blocks {
            match b {
                Block::Heading(l, t) => s += &format!("<h{l}>{}</h{l}>\n", esc(t), l = l.clamp(&2, &6)),
                Block::Paragraph(t) => s += &format!("<p>{}</p>\n", esc(t)),
                Block::Table(h, rows) => {
                    s += "<table><tr>";
                    for c in h {
                        s += &format!("<th>{}</th>", esc(c));
                    }
                    s += "</tr>\n";
                    for r in rows {
                        s += "<tr>";
                        for c in r {
                            s += &format!("<td>{}</td>", esc(c));
                        }
                        s += "</tr>\n";
                    }
                    s += "</table>\n";
                }
                Block::Figure(f, c) => {
                    s += &format!(
                        "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>\n",
                        esc(f),
                        esc(c),
                        esc(c)
                    )
                }
                Block::Code(t) => s += &format!("<pre>{}</pre>\n", esc(t)),
            }
        }
        s + "</body></html>\n"
    }

    /// GitHub-flavoured Markdown.
    pub fn to_markdown(&self) -> String {
        let mut s = format!("# {}\n\n", self.title);
        for b in &self.blocks {
            match b {
                Block::Heading(l, t) => s += &format!("{} {t}\n\n", "#".repeat((*l).clamp(2, 6) as usize)),
                Block::Paragraph(t) => s += &format!("{t}\n\n"),
                Block::Table(h, rows) => {
                    s += &format!("| {} |\n|{}\n", h.join(" | "), "---|".repeat(h.len()));
                    for r in rows {
                        s += &format!("| {} |\n", r.join(" | "));
                    }
                    s += "\n";
                }
                Block::Figure(f, c) => s += &format!("![{c}]({f})\n\n*{c}*\n\n"),
                Block::Code(t) => s += &format!("```\n{t}\n```\n\n"),
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn html_and_markdown_carry_the_same_content() {
        let mut d = Document::new("Report <1>");
        d.h(2, "Results");
        d.p("ΔE_met = −0.7 %");
        d.table(vec!["a".into(), "b".into()], vec![vec!["1".into(), "2".into()]]);
        d.figure("fig7.svg", "Fig. 7");
        let h = d.to_html();
        assert!(h.contains("Report &lt;1&gt;") && h.contains("<td>2</td>") && h.contains("fig7.svg"));
        let m = d.to_markdown();
        assert!(m.contains("| a | b |") && m.contains("![Fig. 7](fig7.svg)") && m.contains("## Results"));
    }
}
