//! `--script FILE`: timed input events for tests and demos. A line is `WHEN EVENT ARGS`; WHEN is
//! `f<N>` (before frame N) or `<N>ms` (once N milliseconds have passed since the window opened).
//! Place: the app drains the due events before each frame and feeds them in as window input.

use std::path::Path;

use super::controls::Input;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum When {
    Frame(u64),
    Ms(f64),
}

#[derive(Debug, Default)]
pub struct Script {
    events: Vec<(When, Vec<Input>)>,
}

fn nums(args: &[&str], n: usize, line: &str) -> Result<Vec<f32>, String> {
    if args.len() != n {
        return Err(format!("{line:?}: expected {n} numbers"));
    }
    args.iter().map(|a| a.parse::<f32>().map_err(|e| format!("{line:?}: {a:?}: {e}"))).collect()
}

pub fn parse(text: &str) -> Result<Script, String> {
    let mut events = Vec::new();
    for raw in text.lines() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let words: Vec<&str> = line.split_whitespace().collect();
        let when = match words[0] {
            w if w.starts_with('f') => When::Frame(w[1..].parse().map_err(|e| format!("{line:?}: frame: {e}"))?),
            w if w.ends_with("ms") => When::Ms(w[..w.len() - 2].parse().map_err(|e| format!("{line:?}: time: {e}"))?),
            w => return Err(format!("{line:?}: {w:?} is neither f<frame> nor <N>ms")),
        };
        let (event, args) = (words.get(1).copied().unwrap_or(""), &words[2.min(words.len())..]);
        let inputs = match event {
            "click" | "rclick" => {
                let v = nums(args, 2, line)?;
                let right = event == "rclick";
                vec![Input::Press { right, x: v[0], y: v[1] }, Input::Release { right, x: v[0], y: v[1] }]
            }
            "drag" => {
                let right = match args.first() {
                    Some(&"left") => false,
                    Some(&"right") => true,
                    _ => return Err(format!("{line:?}: drag left|right X0 Y0 X1 Y1")),
                };
                let v = nums(&args[1..], 4, line)?;
                let mut out = vec![Input::Press { right, x: v[0], y: v[1] }];
                for i in 1..=8 {
                    let t = i as f32 / 8.0;
                    out.push(Input::Move { x: v[0] + t * (v[2] - v[0]), y: v[1] + t * (v[3] - v[1]) });
                }
                out.push(Input::Release { right, x: v[2], y: v[3] });
                out
            }
            "wheel" => vec![Input::Wheel(nums(args, 1, line)?[0])],
            "key" if args.len() == 1 => vec![Input::Key(args[0].to_string())],
            "resize" => {
                let v = nums(args, 2, line)?;
                vec![Input::Resize(v[0] as u32, v[1] as u32)]
            }
            "minimize" => vec![Input::Minimize],
            "restore" => vec![Input::Restore],
            "screenshot" if args.len() == 1 => vec![Input::Screenshot(args[0].into())],
            _ => return Err(format!("{line:?}: unknown event (click, rclick, drag, wheel, key, resize, minimize, restore, screenshot)")),
        };
        events.push((when, inputs));
    }
    Ok(Script { events })
}

pub fn load(path: &Path) -> Result<Script, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse(&text).map_err(|e| format!("{}: {e}", path.display()))
}

impl Script {
    /// The events due before frame `frame`, `ms` milliseconds into the run, in file order.
    pub fn due(&mut self, frame: u64, ms: f64) -> Vec<Input> {
        let mut out = Vec::new();
        let mut rest = Vec::new();
        for (when, inputs) in self.events.drain(..) {
            let due = match when {
                When::Frame(f) => f <= frame,
                When::Ms(t) => t <= ms,
            };
            if due {
                out.extend(inputs);
            } else {
                rest.push((when, inputs));
            }
        }
        self.events = rest;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_parse_into_timed_inputs() {
        let mut s = parse("# demo\nf0 click 10 20\n100ms key T\nf3 resize 64 48\nf2 drag right 0 0 8 8").unwrap();
        assert_eq!(s.due(0, 0.0), vec![Input::Press { right: false, x: 10.0, y: 20.0 }, Input::Release { right: false, x: 10.0, y: 20.0 }]);
        assert!(s.due(1, 50.0).is_empty());
        assert_eq!(s.due(2, 150.0).len(), 1 + 10);
        assert_eq!(s.due(3, 150.0), vec![Input::Resize(64, 48)]);
        assert!(s.events.is_empty());
        assert!(parse("x click 1 2").is_err());
        assert!(parse("f1 jump").is_err());
    }
}
