//! When periodic messages fall due: at every multiple of their period of robot time.

/// The instants `k · period` of a rate; none at rate 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Instants {
    period_ns: Option<i64>,
}

impl Instants {
    pub fn new(rate_hz: f64) -> Self {
        let period_ns = (rate_hz.is_finite() && rate_hz > 0.0).then(|| ((1e9 / rate_hz).round() as i64).max(1));
        Self { period_ns }
    }

    /// Every instant strictly between `t0` and `t1`, in order.
    pub fn between(self, t0: i64, t1: i64) -> Vec<i64> {
        let Some(p) = self.period_ns else { return Vec::new() };
        let first = t0.div_euclid(p) + 1;
        (first..).map(|k| k * p).take_while(|&t| t < t1).collect()
    }
}

/// A periodic message that falls due.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tick {
    Frame(i64),
    State(i64),
}

impl Tick {
    fn time(self) -> i64 {
        match self {
            Tick::Frame(t) | Tick::State(t) => t,
        }
    }
}

/// Frames and states in time order; a frame comes before a state at the same instant.
pub fn merge_ticks(frames: Vec<i64>, states: Vec<i64>) -> Vec<Tick> {
    let mut ticks: Vec<Tick> = frames
        .into_iter()
        .map(Tick::Frame)
        .chain(states.into_iter().map(Tick::State))
        .collect();
    ticks.sort_by_key(|t| (t.time(), matches!(t, Tick::State(_))));
    ticks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_hertz_over_thirty_seconds_gives_thirty_frames() {
        let s = 1_000_000_000;
        let f = Instants::new(1.0).between(5 * s + 1, 35 * s + 1);
        assert_eq!(f.len(), 30);
        assert_eq!((f[0], f[29]), (6 * s, 35 * s));
        assert!(Instants::new(1.0).between(0, s).is_empty(), "both ends are excluded");
        assert!(Instants::new(0.0).between(0, 100 * s).is_empty());
    }

    #[test]
    fn ticks_merge_in_time_order() {
        let t = merge_ticks(vec![10, 20], vec![5, 10, 15]);
        assert_eq!(
            t,
            vec![
                Tick::State(5),
                Tick::Frame(10),
                Tick::State(10),
                Tick::State(15),
                Tick::Frame(20)
            ]
        );
    }
}
