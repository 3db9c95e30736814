//! The table `lighthouse status` prints, and its message when no daemon answered.
use std::fmt::Write as _;

use serde_json::Value;

use super::report::{ClockRow, Report};

/// `1h02m03s`, `2m05s`, `4.2s`.
pub fn duration_text(seconds: f64) -> String {
    if !seconds.is_finite() || seconds < 0.0 {
        return "?".into();
    }
    if seconds < 60.0 {
        return format!("{seconds:.1}s");
    }
    let s = seconds as u64;
    let (h, m, s) = (s / 3600, s / 60 % 60, s % 60);
    if h > 0 {
        format!("{h}h{m:02}m{s:02}s")
    } else {
        format!("{m}m{s:02}s")
    }
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "-".into(), |v| v.to_string())
}

fn scalar(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        Value::Bool(b) => Some(b.to_string()),
        _ => None,
    }
}

/// The fields of a base station's info shown in the table, in this order (see the daemon's
/// `station-info.schema.json`); an info without any of them is shown field by field.
const BASE_FIELDS: &[&str] = &[
    "id",
    "fw_version",
    "protocol_version",
    "mode",
    "hw_version",
    "sys_faults",
    "sys_unlock_count",
    "mote",
    "gateway",
];

fn base_text(info: &Value, age_s: f64) -> String {
    let known: Vec<String> = BASE_FIELDS
        .iter()
        .filter_map(|k| {
            let v = info.get(*k)?;
            let text = match (*k, v.as_u64()) {
                // 0 = A, 1 = B, 2 = C.
                ("mode", Some(m @ 0..=25)) => char::from(b'A' + m as u8).to_string(),
                _ => scalar(v)?,
            };
            Some(format!("{} {text}", k.replace('_', " ")))
        })
        .collect();
    let mut fields = if known.is_empty() {
        info.as_object()
            .into_iter()
            .flatten()
            .filter_map(|(k, v)| Some(format!("{k} {}", scalar(v)?)))
            .take(8)
            .collect()
    } else {
        known
    };
    fields.push(format!("{} ago", duration_text(age_s)));
    fields.join(", ")
}

/// The report as the table `lighthouse status` prints.
pub fn render_table(report: &Report) -> String {
    let mut out = String::new();
    if !report.reachable {
        let _ = writeln!(
            out,
            "no lighthoused reachable: nothing under {}/** answered within {:.1} s",
            report.prefix, report.window_s
        );
        return out;
    }
    if report.daemons.is_empty() {
        let _ = writeln!(out, "daemon: no status sample in the window");
    }
    for d in &report.daemons {
        let mut line = format!("daemon {}: up {}", d.id, duration_text(d.uptime_s));
        if let Some(m) = d.motes {
            let _ = write!(line, ", {m} motes");
        }
        if let Some(t) = &d.tracker {
            let _ = write!(line, ", tracker {t}");
        }
        if let Some(r) = d.fixes_per_s {
            let _ = write!(line, ", {r:.1} fixes/s");
        }
        let _ = write!(
            line,
            ", fixes {}, published {}, queries {}",
            opt(d.fixes),
            opt(d.published),
            opt(d.queries)
        );
        if d.sources_done {
            line.push_str(", sources done");
        }
        if d.trouble.is_empty() {
            line.push_str(", trouble: none");
        } else {
            let t: Vec<String> = d.trouble.iter().map(|(k, n)| format!("{k} {n}")).collect();
            let _ = write!(line, ", trouble: {}", t.join(", "));
        }
        if d.age_s > 2.0 * report.window_s.max(1.0) {
            let _ = write!(line, " (silent for {})", duration_text(d.age_s));
        }
        let _ = writeln!(out, "{line}");
    }
    for g in &report.gateways {
        let l = &g.link;
        let mut line = format!(
            "gateway {} ({}): {}, {} B read",
            g.name,
            g.path.as_deref().unwrap_or("?"),
            g.state,
            l.bytes_read
        );
        if let Some(r) = g.bytes_per_s {
            let _ = write!(line, " ({:.1} kB/s)", r / 1e3);
        }
        if let Some(f) = l.frames {
            let _ = write!(line, ", {f} frames");
        }
        if let Some(e) = l.errors {
            let _ = write!(line, ", {e} errors");
        }
        let _ = write!(line, ", opens {}, failures {}", l.opens, l.failures);
        let _ = writeln!(out, "{line}");
    }
    if report.motes.is_empty() {
        let _ = writeln!(out, "motes: none");
    } else {
        let _ = writeln!(
            out,
            "{:<16}  {:<5}  {:<8}  {:>8}  {:<24}  {:<17}  {:<18}  {:>6}  {:>4}  {:>8}  {:<40}  TRACKER",
            "MOTE",
            "ALIVE",
            "STATE",
            "POSE AGE",
            "POSITION m",
            "STD mm",
            "CLASS",
            "FIX/s",
            "LOST",
            "SEQ",
            "CLOCK (rate, ppm from nominal, std ppm)",
        );
    }
    for m in &report.motes {
        let alive = match (m.alive, m.stale) {
            (true, false) => "yes",
            (true, true) => "stale",
            (false, _) => "no",
        };
        let age = m
            .pose_age_s
            .map_or_else(|| "-".into(), |a| format!("{a:.2}s"));
        let pos = m.position_m.map_or_else(
            || "-".into(),
            |p| format!("{:+.3} {:+.3} {:+.3}", p[0], p[1], p[2]),
        );
        let std = m.std_m.map_or_else(
            || "-".into(),
            |s| format!("{:.1} {:.1} {:.1}", s[0] * 1e3, s[1] * 1e3, s[2] * 1e3),
        );
        let clock = m.clock.as_ref().map_or_else(|| "-".into(), ClockRow::text);
        let tracker = match (&m.tracker, &m.method) {
            (Some(t), Some(me)) if t != me => format!("{t}/{me}"),
            (Some(t), _) => t.clone(),
            (None, Some(me)) => me.clone(),
            (None, None) => "-".into(),
        };
        let _ = writeln!(
            out,
            "{:<16}  {:<5}  {:<8}  {:>8}  {:<24}  {:<17}  {:<18}  {:>6.1}  {:>4}  {:>8}  {:<40}  {}",
            m.id,
            alive,
            m.state.as_deref().unwrap_or("-"),
            age,
            pos,
            std,
            m.class.as_deref().unwrap_or("-"),
            m.fix_rate_hz,
            m.lost_in_window,
            opt(m.seq),
            clock,
            tracker
        );
        if let Some(a) = &m.adaptation {
            let _ = writeln!(out, "  {}", adaptation_text(a));
        }
    }
    for b in &report.bases {
        let _ = writeln!(out, "base {}: {}", b.index, base_text(&b.info, b.age_s));
    }
    if report.malformed.count > 0 {
        let _ = writeln!(
            out,
            "{} malformed samples: {}",
            report.malformed.count,
            report.malformed.examples.join("; ")
        );
    }
    out
}

/// One line of what a mote's tracker adapted to: `adapted: angle noise A az 0.061 el 0.058
/// deg, B ...; motion steady 0.97 agile 0.03`.
fn adaptation_text(a: &lighthouse_api::sample::AdaptationSample) -> String {
    let noise: Vec<String> = a
        .angle_std_deg
        .iter()
        .enumerate()
        .map(|(i, [az, el])| {
            let name = u8::try_from(i)
                .ok()
                .filter(|i| *i < 26)
                .map_or_else(|| i.to_string(), |i| char::from(b'A' + i).to_string());
            format!("{name} az {az:.3} el {el:.3}")
        })
        .collect();
    let mut text = format!("adapted: angle noise {} deg", noise.join(", "));
    if let Some([steady, agile]) = a.motion_models {
        text.push_str(&format!("; motion steady {steady:.2} agile {agile:.2}"));
    }
    if let Some(scale) = a.steady_process_scale {
        text.push_str(&format!(" (steady process noise x{scale:.3})"));
    }
    text
}

/// The message of an unreachable run (exit code 2), with a hint about how to reach a daemon.
pub fn unreachable_message(prefix: &str, window_s: f64, connect: &[String]) -> String {
    let how = if connect.is_empty() {
        "multicast scouting found no daemon (it needs multicast and does not cross routers); \
         give the daemon's or a zenohd router's endpoint with --connect tcp/HOST:7447"
            .to_owned()
    } else {
        format!(
            "connected to {}: is lighthoused running and listening there (zenoh.listen), or \
             the router it publishes to?",
            connect.join(", ")
        )
    };
    format!(
        "no lighthoused reachable: nothing under {prefix}/** answered within {window_s:.1} s; {how}"
    )
}
