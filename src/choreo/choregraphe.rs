//! Choregraphe files: import of `behavior.xar` timelines, `.crg` projects
//! (Choregraphe 1.x) and the two "export to Python" forms; export to the
//! Python bezier form, so a Chorus dance plays with plain NAOqi.
//!
//! Times: a XAR key at frame f of a timeline with `start_frame` s and `fps`
//! plays at (f − s)/fps, as NAOqi's timeline player sends it to ALMotion.
//! Choregraphe's own Python export writes f/fps, one frame later when
//! s = 1; Python files are imported with their times as written.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::model::{resolved_handles, Choreography, Key, Tangent, Track, NAO_H25};
use super::nao::Joint;

/// Why a Choregraphe file could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// The file is not what it claims to be.
    #[error("{origin}: {message}")]
    Invalid {
        /// The file (and member).
        origin: String,
        /// What is wrong, and where.
        message: String,
    },
}

/// An imported dance, with what was left out.
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// The dance.
    pub choreography: Choreography,
    /// The timeline it came from (XAR, CRG).
    pub timeline: Option<String>,
    /// Every timeline with motion in the file.
    pub timelines: Vec<String>,
    /// Actuators the NAO does not have (a Pepper file), with their key counts.
    pub skipped: Vec<(String, usize)>,
}

fn invalid(origin: &str, message: impl Into<String>) -> ImportError {
    ImportError::Invalid {
        origin: origin.to_string(),
        message: message.into(),
    }
}

/// A file's bytes, its name for errors, and its file name.
fn read(path: &Path) -> Result<(Vec<u8>, String, String), ImportError> {
    let bytes = std::fs::read(path).map_err(|source| ImportError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    Ok((bytes, path.display().to_string(), name))
}

/// Imports any supported file, by its extension: `.xar`, `.crg`, `.py`.
/// `timeline` picks a timeline by name (XAR, CRG).
pub fn import_file(path: &Path, timeline: Option<&str>) -> Result<Imported, ImportError> {
    let (bytes, origin, name) = read(path)?;
    let stem = name.split('.').next().unwrap_or("dance").to_string();
    if name.ends_with(".crg") {
        let xar = crg_behavior(&bytes, &origin)?;
        import_xar(&xar, &format!("{origin}:behavior.xar"), timeline)
    } else if name.ends_with(".py") {
        let text = String::from_utf8(bytes).map_err(|_| invalid(&origin, "not UTF-8 text"))?;
        import_python(&text, &origin, &stem)
    } else if name.ends_with(".xar") {
        let text = String::from_utf8(bytes).map_err(|_| invalid(&origin, "not UTF-8 text"))?;
        import_xar(&text, &origin, timeline)
    } else {
        Err(invalid(&origin, "expected a .xar, .crg or .py file"))
    }
}

/// Every timeline of a `.xar` or a `.crg` file, in document order (what
/// `chorus import --list` prints and the studio's import offers); a
/// Python export has none to choose from (empty). A file by another name
/// is read as XAR.
pub fn list_file(path: &Path) -> Result<Vec<TimelineSummary>, ImportError> {
    let (bytes, origin, name) = read(path)?;
    if name.ends_with(".crg") {
        let xar = crg_behavior(&bytes, &origin)?;
        list_xar(&xar, &format!("{origin}:behavior.xar"))
    } else if name.ends_with(".py") {
        Ok(Vec::new())
    } else {
        // A .xar, or a behavior file by another name: read as XAR.
        let text = String::from_utf8(bytes).map_err(|_| invalid(&origin, "not UTF-8 text"))?;
        list_xar(&text, &origin)
    }
}

/// The earliest time an export writes, s: ALMotion takes only positive
/// times, and a millisecond moves the first key by less than a frame.
pub const FIRST_TIME_S: f64 = 0.001;

/// The cycles chosen for an imported dance: the period nearest 2 s (a
/// choreographer can change it in the file).
fn default_cycles(duration_s: f64) -> u32 {
    (duration_s / 2.0).round().clamp(1.0, 1e6) as u32
}

/// One timeline of a `behavior.xar`, as `chorus import --list` shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct TimelineSummary {
    /// Its place among the file's timelines, in document order (`#N` for
    /// `--timeline`).
    pub index: usize,
    /// The names of the boxes it lies in, from the outermost, `/`-joined
    /// (`root/Pos: Blow Kisses`).
    pub path: String,
    /// Its own box's name.
    pub name: String,
    /// Frames per second.
    pub fps: f64,
    /// How deep it is nested in other timelines (0: none).
    pub depth: usize,
    /// Its own actuator curves (not those of timelines inside it).
    pub curves: usize,
    /// Keys on them.
    pub keys: usize,
    /// Its last key's time, s.
    pub duration_s: f64,
}

fn is_element(n: &roxmltree::Node, name: &str) -> bool {
    n.is_element() && n.tag_name().name() == name
}

/// The nearest timeline above `n`.
fn timeline_of<'a, 'i>(n: &roxmltree::Node<'a, 'i>) -> Option<roxmltree::Node<'a, 'i>> {
    n.ancestors().skip(1).find(|a| is_element(a, "Timeline"))
}

/// The timelines of a parsed XAR with an `fps`, in document order, each with
/// its own curves (a curve belongs to the nearest timeline above it: a
/// container's curves are not its children's).
fn timelines<'a, 'i>(doc: &'a roxmltree::Document<'i>) -> Vec<(TimelineSummary, roxmltree::Node<'a, 'i>)> {
    let box_name = |n: &roxmltree::Node| n.attribute("name").unwrap_or("timeline").to_string();
    doc.descendants()
        .filter(|n| is_element(n, "Timeline") && n.attribute("fps").is_some())
        .enumerate()
        .map(|(index, t)| {
            let mut boxes: Vec<String> = t
                .ancestors()
                .filter(|a| is_element(a, "Box"))
                .map(|b| box_name(&b))
                .collect();
            boxes.reverse();
            let name = t
                .parent()
                .filter(|p| is_element(p, "Box"))
                .map_or("timeline".to_string(), |b| box_name(&b));
            let fps = t
                .attribute("fps")
                .and_then(|f| f.trim().parse::<f64>().ok())
                .unwrap_or(0.0);
            let own: Vec<roxmltree::Node> = t
                .descendants()
                .filter(|c| is_element(c, "ActuatorCurve") && timeline_of(c).map(|o| o.id()) == Some(t.id()))
                .collect();
            let frames = own.iter().flat_map(|c| c.children().filter(|k| is_element(k, "Key")));
            let (mut keys, mut last) = (0, 0.0f64);
            for k in frames {
                keys += 1;
                if let Some(f) = k.attribute("frame").and_then(|f| f.trim().parse::<f64>().ok()) {
                    last = last.max(f);
                }
            }
            let depth = t.ancestors().skip(1).filter(|a| is_element(a, "Timeline")).count();
            (
                TimelineSummary {
                    index,
                    path: if boxes.is_empty() {
                        name.clone()
                    } else {
                        boxes.join("/")
                    },
                    name,
                    fps,
                    depth,
                    curves: own.len(),
                    keys,
                    duration_s: if fps > 0.0 { last / fps } else { 0.0 },
                },
                t,
            )
        })
        .collect()
}

/// Every timeline of a `behavior.xar` (for `chorus import --list`).
pub fn list_xar(text: &str, origin: &str) -> Result<Vec<TimelineSummary>, ImportError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| invalid(origin, format!("not valid XML: {e}")))?;
    Ok(timelines(&doc).into_iter().map(|(s, _)| s).collect())
}

/// Imports a timeline from a `behavior.xar`: the one `wanted` names (its
/// box name, its path `root/Pos: Blow Kisses`, or `#N` its index, where
/// names repeat), else the one with the most keys of its own. Each timeline
/// is a dance of its own, timed with its own fps: a container's curves are
/// never merged with those of the timelines inside it.
pub fn import_xar(text: &str, origin: &str, wanted: Option<&str>) -> Result<Imported, ImportError> {
    let doc = roxmltree::Document::parse(text).map_err(|e| invalid(origin, format!("not valid XML: {e}")))?;
    let is = is_element;
    let all = timelines(&doc);
    let with_motion: Vec<&(TimelineSummary, roxmltree::Node)> = all.iter().filter(|(s, _)| s.keys > 0).collect();
    let names: Vec<String> = with_motion.iter().map(|(s, _)| s.name.clone()).collect();
    let listing = || {
        with_motion
            .iter()
            .map(|(s, _)| format!("#{} {}", s.index, s.path))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (summary, chosen) = match wanted {
        Some(w) => {
            let by_index = w.strip_prefix('#').and_then(|n| n.parse::<usize>().ok());
            let found: Vec<&(TimelineSummary, roxmltree::Node)> = all
                .iter()
                .filter(|(s, _)| match by_index {
                    Some(i) => s.index == i,
                    None if w.contains('/') => s.path == w,
                    None => s.name == w,
                })
                .collect();
            match found.as_slice() {
                [one] => (&one.0, one.1),
                [] => {
                    return Err(invalid(
                        origin,
                        format!("no timeline `{w}`; timelines with motion: {}", listing()),
                    ))
                }
                many => {
                    return Err(invalid(
                        origin,
                        format!(
                            "{} timelines are named `{w}`: give its path or its index ({})",
                            many.len(),
                            many.iter()
                                .map(|(s, _)| format!("#{} {}", s.index, s.path))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ))
                }
            }
        }
        None => {
            let best = with_motion
                .iter()
                .copied()
                .fold(None::<&(TimelineSummary, roxmltree::Node)>, |best, t| match best {
                    Some(b) if b.0.keys >= t.0.keys => Some(b),
                    _ => Some(t),
                })
                .ok_or_else(|| {
                    invalid(
                        origin,
                        "no timeline with motion (a Timeline with fps and keys of its own)",
                    )
                })?;
            (&best.0, best.1)
        }
    };
    let chosen = &chosen;
    let line = |n: &roxmltree::Node| doc.text_pos_at(n.range().start).row;
    let num = |n: &roxmltree::Node, attr: &str| -> Result<Option<f64>, ImportError> {
        match n.attribute(attr) {
            None => Ok(None),
            Some(s) => s
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .map(Some)
                .ok_or_else(|| {
                    invalid(
                        origin,
                        format!(
                            "line {}: <{}> {attr}=\"{s}\" is not a finite number",
                            line(n),
                            n.tag_name().name()
                        ),
                    )
                }),
        }
    };
    let fps = num(chosen, "fps")?.filter(|f| *f > 0.0).ok_or_else(|| {
        invalid(
            origin,
            format!("line {}: Timeline fps must be a positive number", line(chosen)),
        )
    })?;
    // Frame f plays f/fps after the timeline starts, as Choregraphe's own
    // Python export writes it (frames count from 1; `start_frame` does not
    // move them): the XAR, the .crg and the Python export of one dance then
    // give the same times.
    let end = num(chosen, "end_frame")?.unwrap_or(-1.0);
    let mut tracks = Vec::new();
    let mut skipped = Vec::new();
    let mut last_frame = 0.0f64;
    let own = |c: &roxmltree::Node| timeline_of(c).map(|o| o.id()) == Some(chosen.id());
    for curve in chosen.descendants().filter(|n| is(n, "ActuatorCurve") && own(n)) {
        let actuator = curve
            .attribute("actuator")
            .ok_or_else(|| invalid(origin, format!("line {}: ActuatorCurve without actuator", line(&curve))))?;
        let mute = curve.attribute("mute") == Some("1");
        let unit = curve
            .attribute("unit")
            .and_then(|u| u.trim().parse::<i32>().ok())
            .unwrap_or(-1);
        let hand = actuator == "LHand" || actuator == "RHand";
        let scale = match unit {
            0 => std::f64::consts::PI / 180.0,
            1 => 1.0,
            _ if hand => 1.0,
            _ => std::f64::consts::PI / 180.0,
        };
        let mut keys = Vec::new();
        for k in curve.children().filter(|n| is(n, "Key")) {
            let frame =
                num(&k, "frame")?.ok_or_else(|| invalid(origin, format!("line {}: Key without frame", line(&k))))?;
            let value =
                num(&k, "value")?.ok_or_else(|| invalid(origin, format!("line {}: Key without value", line(&k))))?;
            let mut key = Key::auto(frame / fps, value * scale);
            for tan in k.children().filter(|n| is(n, "Tangent")) {
                let dx = num(&tan, "abscissaParam")?.unwrap_or(0.0) / fps;
                let dy = num(&tan, "ordinateParam")?.unwrap_or(0.0) * scale;
                let t = match tan.attribute("interpType").unwrap_or("bezier") {
                    "linear" | "none" => Tangent::Linear,
                    "constant" | "piecewise constant" => Tangent::Constant,
                    "bezier auto" | "bezier_auto" => Tangent::Auto,
                    "bezier" | "bezier sym" | "bezier smooth" | "bezier harsh" => Tangent::Bezier(dx, dy),
                    other => {
                        return Err(invalid(
                            origin,
                            format!("line {}: unknown interpType `{other}`", line(&tan)),
                        ))
                    }
                };
                match tan.attribute("side") {
                    Some("left") => key.left = t,
                    Some("right") => key.right = t,
                    other => {
                        return Err(invalid(
                            origin,
                            format!("line {}: Tangent side {:?}, expected left or right", line(&tan), other),
                        ))
                    }
                }
            }
            if !mute {
                last_frame = last_frame.max(frame);
            }
            keys.push(key);
        }
        keys.sort_by(|a, b| a.t.total_cmp(&b.t));
        if Joint::from_name(actuator).is_none() {
            skipped.push((actuator.to_string(), keys.len()));
            continue;
        }
        tracks.push(Track {
            joint: actuator.to_string(),
            mute,
            keys,
        });
    }
    let end_frame = if end < 0.0 { last_frame } else { end.max(last_frame) };
    let duration_s = (end_frame / fps).max(1.0 / fps);
    let name = summary.name.clone();
    Ok(Imported {
        choreography: Choreography {
            format: 1,
            name: name.clone(),
            robot: NAO_H25.into(),
            duration_s,
            cycles: default_cycles(duration_s),
            music: None,
            tracks,
        },
        timeline: Some(summary.path.clone()),
        timelines: names,
        skipped,
    })
}

/// What a `.crg`'s `data.tar.gz` may unpack to at most: a project's
/// behaviors are kilobytes to a few megabytes, and the input decides how
/// much a gzip stream inflates.
const MAX_UNPACKED_BYTES: u64 = 64 << 20;

/// The `behavior.xar` inside a Choregraphe 1.x `.crg`: an `ar` archive
/// whose `data.tar.gz` member holds it.
pub fn crg_behavior(bytes: &[u8], origin: &str) -> Result<String, ImportError> {
    const MAGIC: &[u8] = b"!<arch>\n";
    if !bytes.starts_with(MAGIC) {
        return Err(invalid(origin, "not a .crg (an ar archive starts with !<arch>)"));
    }
    let mut at = MAGIC.len();
    while at + 60 <= bytes.len() {
        let header = &bytes[at..at + 60];
        let name = String::from_utf8_lossy(&header[0..16])
            .trim()
            .trim_end_matches('/')
            .to_string();
        let size: usize = String::from_utf8_lossy(&header[48..58])
            .trim()
            .parse()
            .map_err(|_| invalid(origin, format!("ar member `{name}` at byte {at}: bad size")))?;
        let data_start = at + 60;
        let data = data_start
            .checked_add(size)
            .and_then(|end| bytes.get(data_start..end))
            .ok_or_else(|| invalid(origin, format!("ar member `{name}` runs past the end of the file")))?;
        if name == "data.tar.gz" {
            // One gzip stream followed by zero padding: a plain GzDecoder
            // stops at the end of the stream.
            let mut tar = Vec::new();
            flate2::read::GzDecoder::new(data)
                .take(MAX_UNPACKED_BYTES + 1)
                .read_to_end(&mut tar)
                .map_err(|e| invalid(origin, format!("data.tar.gz: {e}")))?;
            if tar.len() as u64 > MAX_UNPACKED_BYTES {
                return Err(invalid(
                    origin,
                    format!("data.tar.gz unpacks to more than {} MiB", MAX_UNPACKED_BYTES >> 20),
                ));
            }
            let mut archive = tar::Archive::new(&tar[..]);
            let entries = archive
                .entries()
                .map_err(|e| invalid(origin, format!("data.tar.gz: {e}")))?;
            for entry in entries {
                let mut entry = entry.map_err(|e| invalid(origin, format!("data.tar.gz: {e}")))?;
                let is_behavior = entry
                    .path()
                    .map(|p| p.file_name().is_some_and(|n| n == "behavior.xar"))
                    .unwrap_or(false);
                if is_behavior {
                    let mut text = String::new();
                    entry
                        .read_to_string(&mut text)
                        .map_err(|e| invalid(origin, format!("behavior.xar: {e}")))?;
                    return Ok(text);
                }
            }
            return Err(invalid(origin, "data.tar.gz holds no behavior.xar"));
        }
        // Checked above: data_start + size is within the file.
        at = data_start + size + (size % 2);
    }
    Err(invalid(origin, "no data.tar.gz member"))
}

/// A number or a list, as Python writes them in an export.
#[derive(Debug, Clone, PartialEq)]
enum Value {
    Num(f64),
    List(Vec<Value>),
}

/// Lists nest at most this deep in a value: an export's keys are three
/// deep (keys, a joint's keys, a key's handle), and the input decides the
/// recursion, which must not overflow the stack.
const MAX_LIST_DEPTH: usize = 16;

/// A Python literal as Choregraphe writes one: a number, or a list of them
/// (nested), with Python's own syntax (commas between items, one trailing
/// comma allowed, no empty items). Returns the value and the byte offset
/// after it; errors carry the byte offset where they are.
fn parse_value(s: &str) -> Result<(Value, usize), PyError> {
    fn skip_ws(b: &[u8], i: &mut usize) {
        while *i < b.len() && (b[*i] == b' ' || b[*i] == b'\t') {
            *i += 1;
        }
    }
    fn number(b: &[u8], i: &mut usize) -> Result<f64, PyError> {
        let from = *i;
        if matches!(b.get(*i), Some(b'-' | b'+')) {
            *i += 1;
        }
        let digits = |i: &mut usize| {
            let start = *i;
            while *i < b.len() && b[*i].is_ascii_digit() {
                *i += 1;
            }
            *i - start
        };
        let int_digits = digits(i);
        let mut frac_digits = 0;
        let mut point = false;
        if b.get(*i) == Some(&b'.') {
            point = true;
            *i += 1;
            frac_digits = digits(i);
        }
        if int_digits + frac_digits == 0 {
            let shown = String::from_utf8_lossy(&b[from..(from + 12).min(b.len())]).into_owned();
            return Err((from, format!("expected a number at `{shown}`")));
        }
        let mut exponent = false;
        if matches!(b.get(*i), Some(b'e' | b'E')) {
            exponent = true;
            *i += 1;
            if matches!(b.get(*i), Some(b'-' | b'+')) {
                *i += 1;
            }
            if digits(i) == 0 {
                return Err((*i, "an exponent needs digits".into()));
            }
        }
        let text = std::str::from_utf8(&b[from..*i]).unwrap_or("");
        let unsigned = text.trim_start_matches(['-', '+']);
        if !point && !exponent && unsigned.len() > 1 && unsigned.starts_with('0') && unsigned.bytes().any(|c| c != b'0')
        {
            // Python 3: "leading zeros in decimal integer literals are not permitted".
            return Err((from, format!("`{text}`: a whole number does not start with 0")));
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            // Python reads 1e999 as inf: no angle or time.
            Ok(_) => Err((from, format!("`{text}` is not a finite number"))),
            Err(_) => Err((from, format!("`{text}` is not a number"))),
        }
    }
    fn inner(b: &[u8], i: &mut usize, depth: usize) -> Result<Value, PyError> {
        skip_ws(b, i);
        if b.get(*i) != Some(&b'[') {
            return number(b, i).map(Value::Num);
        }
        if depth >= MAX_LIST_DEPTH {
            return Err((*i, format!("lists nested deeper than {MAX_LIST_DEPTH}")));
        }
        *i += 1;
        let mut items = Vec::new();
        loop {
            skip_ws(b, i);
            match b.get(*i) {
                Some(b']') => {
                    *i += 1;
                    return Ok(Value::List(items));
                }
                None => return Err((*i, "a list is not closed".into())),
                Some(b',') => return Err((*i, "a comma with no item before it".into())),
                _ => {}
            }
            items.push(inner(b, i, depth + 1)?);
            skip_ws(b, i);
            match b.get(*i) {
                Some(b',') => *i += 1,
                Some(b']') => {}
                None => return Err((*i, "a list is not closed".into())),
                Some(_) => return Err((*i, "expected `,` or `]` after an item".into())),
            }
        }
    }
    let b = s.as_bytes();
    let mut i = 0;
    let v = inner(b, &mut i, 0)?;
    Ok((v, i))
}

/// Where in a line a Python error is (0-based byte), and what it is.
type PyError = (usize, String);

/// One line of a Choregraphe Python export, as Choregraphe writes it.
enum PyLine<'a> {
    /// Nothing that matters: blank, a comment, the imports, the three
    /// `list()`, the try block that plays the lists.
    Other,
    /// `names.append("JOINT")`.
    Name(&'a str),
    /// `times.append(…)` or `keys.append(…)`: the value and its column
    /// (0-based byte) in the line.
    Times(&'a str, usize),
    Keys(&'a str, usize),
}

/// Reads a line of the subset of Python that Choregraphe writes; anything
/// else (which Python might read, or refuse) is an error with its column.
fn python_line(line: &str) -> Result<PyLine<'_>, PyError> {
    let body = line.trim_end();
    let indent = body.len() - body.trim_start().len();
    let l = body.trim_start();
    if l.is_empty() || l.starts_with('#') {
        return Ok(PyLine::Other);
    }
    const FIXED: [&str; 4] = [
        "names = list()",
        "times = list()",
        "keys = list()",
        "from naoqi import ALProxy",
    ];
    const PLAY: [&str; 8] = [
        "try:",
        "except BaseException as err:",
        "except BaseException, err:",
        "print(err)",
        "print err",
        "motion = ALProxy(\"ALMotion\")",
        "motion.angleInterpolationBezier(names, times, keys)",
        "motion.angleInterpolation(names, keys, times, True)",
    ];
    if (indent == 0 && FIXED.contains(&l)) || PLAY.contains(&l) {
        return Ok(PyLine::Other);
    }
    if indent > 0 {
        return Err((0, "unexpected indent".into()));
    }
    let call = |prefix: &str| -> Option<Result<(&str, usize), PyError>> {
        let rest = l.strip_prefix(prefix)?;
        Some(match rest.strip_suffix(')') {
            Some(arg) => Ok((arg, prefix.len())),
            None => Err((
                l.len(),
                format!("`{}` is not closed with `)`", prefix.trim_end_matches('(')),
            )),
        })
    };
    if let Some(r) = call("names.append(") {
        let (arg, at) = r?;
        let quote = arg.chars().next().filter(|c| *c == '"' || *c == '\'');
        let Some(q) = quote else {
            return Err((at, "a joint name is a quoted string".into()));
        };
        let inside = &arg[1..];
        return match inside.find(q) {
            Some(end) if end + 2 == arg.len() => Ok(PyLine::Name(&inside[..end])),
            Some(end) => Err((at + end + 2, "unexpected text after the joint's name".into())),
            None => Err((
                at,
                "the joint's name is not closed (a string without its closing quote)".into(),
            )),
        };
    }
    for (prefix, keys) in [("times.append(", false), ("keys.append(", true)] {
        if let Some(r) = call(prefix) {
            let (arg, at) = r?;
            return Ok(if keys {
                PyLine::Keys(arg, at)
            } else {
                PyLine::Times(arg, at)
            });
        }
    }
    let shown: String = l.chars().take(40).collect();
    Err((0, format!("not part of a Choregraphe export: `{shown}`")))
}

/// Imports Choregraphe's "export to Python", either form: bezier (each key
/// `[angle, [type, dTime, dAngle], [type, dTime, dAngle]]`) or simplified
/// (plain angles, played as auto-Bézier). The file is parsed, never run.
pub fn import_python(text: &str, origin: &str, name: &str) -> Result<Imported, ImportError> {
    let mut names: Vec<(String, usize)> = Vec::new();
    let mut times: Vec<Vec<f64>> = Vec::new();
    let mut keys: Vec<Vec<Value>> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        // Errors say file:line:column (1-based), as Python's do.
        let at = |col: usize, what: String| invalid(&format!("{origin}:{line_no}:{}", col + 1), what);
        let indent = line.len() - line.trim_start().len();
        let parsed = python_line(line).map_err(|(col, e)| at(indent + col, e))?;
        let value = |arg: &str, col: usize| -> Result<Value, ImportError> {
            let col = indent + col;
            let (v, end) = parse_value(arg).map_err(|(c, e)| at(col + c, e))?;
            if !arg[end..].trim().is_empty() {
                return Err(at(col + end, "unexpected text after the list".into()));
            }
            Ok(v)
        };
        match parsed {
            PyLine::Other => {}
            PyLine::Name(joint) => names.push((joint.to_string(), line_no)),
            PyLine::Times(arg, col) => {
                let Value::List(items) = value(arg, col)? else {
                    return Err(at(indent + col, "times must be a list".into()));
                };
                let ts = items
                    .into_iter()
                    .map(|x| match x {
                        Value::Num(t) => Ok(t),
                        Value::List(_) => Err(at(indent + col, "a time must be a number".into())),
                    })
                    .collect::<Result<Vec<f64>, _>>()?;
                times.push(ts);
            }
            PyLine::Keys(arg, col) => {
                let Value::List(items) = value(arg, col)? else {
                    return Err(at(indent + col, "keys must be a list".into()));
                };
                keys.push(items);
            }
        }
    }
    if names.is_empty() {
        return Err(invalid(origin, "no names.append(...): not a Choregraphe Python export"));
    }
    if names.len() != times.len() || names.len() != keys.len() {
        return Err(invalid(
            origin,
            format!(
                "{} names, {} times and {} keys lists: they must match",
                names.len(),
                times.len(),
                keys.len()
            ),
        ));
    }
    let mut tracks = Vec::new();
    let mut skipped = Vec::new();
    let mut duration_s: f64 = 0.0;
    for (((joint, line_no), ts), ks) in names.into_iter().zip(times).zip(keys) {
        if ts.len() != ks.len() {
            return Err(invalid(
                origin,
                format!("line {line_no}: {joint} has {} times and {} keys", ts.len(), ks.len()),
            ));
        }
        let handle = |h: &Value| -> Option<(f64, f64)> {
            match h {
                Value::List(v) if v.len() == 3 => match (&v[1], &v[2]) {
                    (Value::Num(dt), Value::Num(dv)) => Some((*dt, *dv)),
                    _ => None,
                },
                _ => None,
            }
        };
        let mut out = Vec::with_capacity(ts.len());
        for (t, k) in ts.iter().zip(&ks) {
            let key = match k {
                Value::Num(v) => Key::auto(*t, *v),
                Value::List(parts) => match parts.as_slice() {
                    [Value::Num(v), l, r] => {
                        let (l, r) = handle(l).zip(handle(r)).ok_or_else(|| {
                            invalid(
                                origin,
                                format!("{joint} at {t} s: a handle is not [type, dTime, dAngle]"),
                            )
                        })?;
                        Key {
                            t: *t,
                            v: *v,
                            left: Tangent::Bezier(l.0, l.1),
                            right: Tangent::Bezier(r.0, r.1),
                        }
                    }
                    _ => {
                        return Err(invalid(
                            origin,
                            format!("{joint} at {t} s: expected [angle, handle, handle]"),
                        ))
                    }
                },
            };
            duration_s = duration_s.max(*t);
            out.push(key);
        }
        if Joint::from_name(&joint).is_none() {
            skipped.push((joint, out.len()));
            continue;
        }
        tracks.push(Track {
            joint,
            mute: false,
            keys: out,
        });
    }
    let duration_s = duration_s.max(0.04);
    Ok(Imported {
        choreography: Choreography {
            format: 1,
            name: name.to_string(),
            robot: NAO_H25.into(),
            duration_s,
            cycles: default_cycles(duration_s),
            music: None,
            tracks,
        },
        timeline: None,
        timelines: Vec::new(),
        skipped,
    })
}

/// Choregraphe's Python bezier form of a dance: `names`, `times` and `keys`
/// lists played by `ALMotion.angleInterpolationBezier`. Every handle is
/// written resolved (auto tangents computed, linear segments as straight
/// cubics). Times are the dance's own, so that importing the export gives
/// the dance back and a NAO playing it keeps time with the music; only a
/// key at 0 s, which ALMotion does not take (its times must be positive),
/// is written at [`FIRST_TIME_S`], with a warning. Returns the text and the
/// warnings (also for constant segments, which a cubic cannot hold exactly
/// and are written as a smooth step).
pub fn export_python(c: &Choreography) -> (String, Vec<String>) {
    let mut warnings = Vec::new();
    let mut s = format!(
        "# Choregraphe bezier export in Python, written by Chorus from `{}`.\n\
         # Times in seconds, angles in radians; play with ALMotion.angleInterpolationBezier.\n\
         from naoqi import ALProxy\n\
         names = list()\ntimes = list()\nkeys = list()\n\n",
        c.name
    );
    for track in &c.tracks {
        if track.mute || Joint::from_name(&track.joint).is_none() || track.keys.is_empty() {
            continue;
        }
        let keys = &track.keys;
        let handles = resolved_handles(keys);
        let n = keys.len();
        let mut ts = Vec::with_capacity(n);
        let mut ks = Vec::with_capacity(n);
        for i in 0..n {
            let k = keys[i];
            let (mut l, mut r) = handles[i];
            // Straight segments: handles a third of the way along the line.
            if let Some(p) = i.checked_sub(1).map(|p| keys[p]) {
                if matches!(k.left, Tangent::Linear | Tangent::Constant) || matches!(p.right, Tangent::Constant) {
                    let d = k.t - p.t;
                    let dv = if p.right == Tangent::Constant { 0.0 } else { k.v - p.v };
                    l = (-d / 3.0, -dv / 3.0);
                }
            }
            if let Some(nx) = keys.get(i + 1).copied() {
                if matches!(k.right, Tangent::Linear | Tangent::Constant) {
                    let d = nx.t - k.t;
                    let dv = if k.right == Tangent::Constant {
                        warnings.push(format!(
                            "{} at {:.3} s: a constant segment is written as a smooth step",
                            track.joint, k.t
                        ));
                        0.0
                    } else {
                        nx.v - k.v
                    };
                    r = (d / 3.0, dv / 3.0);
                }
            }
            let t = if k.t < FIRST_TIME_S {
                warnings.push(format!(
                    "{} at {:.3} s: written at {FIRST_TIME_S} s (ALMotion's times are positive)",
                    track.joint, k.t
                ));
                FIRST_TIME_S
            } else {
                k.t
            };
            ts.push(format!("{t}"));
            ks.push(format!("[{}, [3, {}, {}], [3, {}, {}]]", k.v, l.0, l.1, r.0, r.1));
        }
        s += &format!(
            "names.append(\"{}\")\ntimes.append([{}])\nkeys.append([{}])\n\n",
            track.joint,
            ts.join(", "),
            ks.join(", ")
        );
    }
    s += "try:\n  # uncomment the following line and modify the IP if you use this script outside Choregraphe.\n  # motion = ALProxy(\"ALMotion\", IP, 9559)\n  motion = ALProxy(\"ALMotion\")\n  motion.angleInterpolationBezier(names, times, keys)\nexcept BaseException as err:\n  print(err)\n";
    (s, warnings)
}
