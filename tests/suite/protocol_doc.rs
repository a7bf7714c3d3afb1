//! Every example in docs/protocol.md parses (or is refused) as the page says.

use chorus::protocol::{Frame, Framer, Message};

fn blocks<'a>(doc: &'a str, tag: &str) -> Vec<&'a str> {
    let open = format!("```{tag}\n");
    let mut out = Vec::new();
    let mut rest = doc;
    while let Some(i) = rest.find(&open) {
        let body = &rest[i + open.len()..];
        let end = body.find("```").expect("unterminated block");
        out.push(&body[..end]);
        rest = &body[end..];
    }
    out
}

#[test]
fn every_example_in_the_protocol_doc() {
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/protocol.md")).expect("docs/protocol.md");
    let mut valid = 0;
    for block in blocks(&doc, "wire") {
        for line in block.lines().filter(|l| !l.trim().is_empty()) {
            let mut framer = Framer::new();
            let mut messages = Vec::new();
            framer.push(line.as_bytes(), |f| match f {
                Frame::Message(m) => messages.push(m),
                Frame::Invalid(e) => panic!("`{line}` does not parse: {e}"),
            });
            assert_eq!(framer.pending(), 0, "`{line}` is not terminated");
            let formatted: String = messages.iter().map(Message::to_wire).collect();
            assert_eq!(formatted, line, "formatting does not give back the example");
            valid += messages.len();
        }
    }
    let mut invalid = 0;
    for block in blocks(&doc, "wire-invalid") {
        for line in block.lines().filter(|l| !l.trim().is_empty()) {
            let (text, code) = line.split_once(" → ").expect("`MESSAGE → code`");
            let err = Message::parse(text.as_bytes()).expect_err(text);
            assert_eq!(err.code().as_str(), code, "`{text}`: {err}");
            let secret = ["kappa:", "stop:", "estop:", "release:", "cue:", "identify:", "auth:"]
                .iter()
                .any(|w| text.starts_with(w));
            if secret {
                // The token or proof is hidden, the rest quoted.
                let token = text.split(':').nth(1).unwrap_or_default();
                let e = err.to_string();
                assert!(
                    e.contains("<hidden>") && !e.contains(token),
                    "the error shows the secret: {e}"
                );
            } else {
                assert!(
                    err.to_string().contains(&text[..text.len().min(20)]),
                    "the error quotes the message: {err}"
                );
            }
            invalid += 1;
        }
    }
    assert!(
        valid >= 20 && invalid >= 10,
        "examples found: {valid} valid, {invalid} invalid"
    );
}
