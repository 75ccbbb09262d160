//! The knot detector: the knot type of an open polyline once a [`Closure`] joins its ends
//! (projected crossings, Gauss code, Reidemeister I/II reduction, the knot determinant; see the
//! [`knot`](super) module's documentation).

use ropeline_sim::RopeState;
use serde::{Deserialize, Serialize};

use super::closure::Closure;

/// What the detector found in one closure of one rope state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct KnotReport {
    /// Crossings of the closed curve's projection (rope and closure), before reduction.
    pub crossings: usize,
    /// Crossings left after Reidemeister I and II reduction.
    pub reduced_crossings: usize,
    /// Sum of the signs of the reduced crossings (+1 right-handed, −1 left-handed).
    pub reduced_writhe: i64,
    /// The knot determinant `|Δ(−1)|`: 1 for the unknot, 3 for the trefoil. `None` when the input
    /// was not finite or the value could not be computed exactly (over 95 crossings or over `u64`).
    pub determinant: Option<u64>,
    /// The closed rope is certainly knotted: its determinant is odd and greater than 1.
    pub is_knotted: bool,
}

impl KnotReport {
    fn invalid() -> Self {
        Self {
            crossings: 0,
            reduced_crossings: 0,
            reduced_writhe: 0,
            determinant: None,
            is_knotted: false,
        }
    }

    /// The knot is an overhand knot (a trefoil, either handedness): determinant 3.
    pub fn is_overhand(&self) -> bool {
        self.is_knotted && self.determinant == Some(3)
    }
}

/// A rope state's segment centres, clamped end first.
pub fn polyline(state: &RopeState) -> Vec<[f64; 3]> {
    state.segments.iter().map(|s| [s.x, s.y, s.z]).collect()
}

/// The detector's full report for an open polyline of 3D points (x, y in the table plane, z up)
/// closed by `closure`.
pub fn analyse_polyline(points: &[[f64; 3]], closure: Closure) -> KnotReport {
    let Some(diagram) = Diagram::of_open_polyline(points, closure) else {
        return KnotReport::invalid();
    };
    let reduced = diagram.reduced();
    let verdict = diagram.determinant();
    KnotReport {
        crossings: diagram.crossing_count(),
        reduced_crossings: reduced.crossing_count(),
        reduced_writhe: reduced.writhe(),
        determinant: verdict.exact.and_then(|d| u64::try_from(d).ok()),
        is_knotted: verdict.knotted,
    }
}

/// One passage of the curve through a crossing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Visit {
    /// Index of the crossing, into [`Diagram::signs`].
    pub crossing: usize,
    /// Whether the curve passes over the other strand here.
    pub over: bool,
}

/// A knot diagram as its Gauss code: the crossings met walking once around the closed curve.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Diagram {
    /// The visits in order along the curve, each crossing exactly twice (once over, once under).
    pub code: Vec<Visit>,
    /// Each crossing's sign, +1 (right-handed) or −1 (left-handed).
    pub signs: Vec<i8>,
}

/// One edge of the closed curve projected onto the table, with its heights at both ends.
#[derive(Debug, Clone, Copy)]
struct Edge {
    a: [f64; 2],
    b: [f64; 2],
    za: f64,
    zb: f64,
}

impl Edge {
    fn dir(&self) -> [f64; 2] {
        [self.b[0] - self.a[0], self.b[1] - self.a[1]]
    }

    fn z_at(&self, t: f64) -> f64 {
        self.za + t * (self.zb - self.za)
    }
}

fn cross(u: [f64; 2], v: [f64; 2]) -> f64 {
    u[0] * v[1] - u[1] * v[0]
}

/// The closed curve: the rope's edges, then the closing path's (see [`Closure`]). Edges of zero
/// projected length (the closures' verticals among them) are left out. `None` if any point is not
/// finite.
fn closed_edges(points: &[[f64; 3]], closure: Closure) -> Option<Vec<Edge>> {
    if points.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    let Some(&first) = points.first() else {
        return Some(Vec::new());
    };
    let mut curve = points.to_vec();
    let path = closure.path(points);
    if !path.is_empty() {
        curve.extend(path);
        curve.push(first);
    }
    let mut edges: Vec<Edge> = curve
        .windows(2)
        .map(|w| Edge {
            a: [w[0][0], w[0][1]],
            b: [w[1][0], w[1][1]],
            za: w[0][2],
            zb: w[1][2],
        })
        .collect();
    edges.retain(|e| {
        let d = e.dir();
        d[0] != 0.0 || d[1] != 0.0
    });
    Some(edges)
}

impl Diagram {
    /// The diagram of an open polyline closed by `closure`, its code starting at the first point.
    /// `None` if any coordinate is not finite.
    pub fn of_open_polyline(points: &[[f64; 3]], closure: Closure) -> Option<Self> {
        Some(Self::of_edges(&closed_edges(points, closure)?))
    }

    fn of_edges(edges: &[Edge]) -> Self {
        let m = edges.len();
        // (edge, parameter along it, visit)
        let mut visits: Vec<(usize, f64, Visit)> = Vec::new();
        let mut signs = Vec::new();
        for i in 0..m {
            for j in i + 2..m {
                if i == 0 && j == m - 1 {
                    continue; // adjacent around the closed curve
                }
                let (ei, ej) = (&edges[i], &edges[j]);
                let (r, s) = (ei.dir(), ej.dir());
                let denom = cross(r, s);
                if denom == 0.0 || !denom.is_finite() {
                    continue; // parallel: no transverse crossing
                }
                let q = [ej.a[0] - ei.a[0], ej.a[1] - ei.a[1]];
                let t = cross(q, s) / denom;
                let u = cross(q, r) / denom;
                if !((0.0..1.0).contains(&t) && (0.0..1.0).contains(&u)) {
                    continue;
                }
                let i_over = ei.z_at(t) >= ej.z_at(u);
                // sign of over × under, with r along edge i and s along edge j
                let positive = (denom > 0.0) == i_over;
                let crossing = signs.len();
                signs.push(if positive { 1 } else { -1 });
                visits.push((i, t, Visit { crossing, over: i_over }));
                visits.push((
                    j,
                    u,
                    Visit {
                        crossing,
                        over: !i_over,
                    },
                ));
            }
        }
        visits.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
        Self {
            code: visits.into_iter().map(|v| v.2).collect(),
            signs,
        }
    }

    pub fn crossing_count(&self) -> usize {
        self.signs.len()
    }

    /// Sum of the crossings' signs.
    pub fn writhe(&self) -> i64 {
        self.signs.iter().map(|&s| i64::from(s)).sum()
    }

    /// For each crossing, the positions of its two visits in the code.
    fn positions(&self) -> Vec<[usize; 2]> {
        let mut pos = vec![[usize::MAX; 2]; self.signs.len()];
        for (p, v) in self.code.iter().enumerate() {
            let slot = &mut pos[v.crossing];
            if slot[0] == usize::MAX {
                slot[0] = p;
            } else {
                slot[1] = p;
            }
        }
        pos
    }

    /// The diagram with the given crossings removed, the rest renumbered in order.
    fn without(&self, removed: &[usize]) -> Self {
        let mut renumber = vec![usize::MAX; self.signs.len()];
        let mut signs = Vec::new();
        for (c, &s) in self.signs.iter().enumerate() {
            if !removed.contains(&c) {
                renumber[c] = signs.len();
                signs.push(s);
            }
        }
        let code = self
            .code
            .iter()
            .filter(|v| renumber[v.crossing] != usize::MAX)
            .map(|v| Visit {
                crossing: renumber[v.crossing],
                over: v.over,
            })
            .collect();
        Self { code, signs }
    }

    /// One Reidemeister I or II move, if one applies.
    fn reduce_once(&self) -> Option<Self> {
        let n = self.code.len();
        if n < 2 {
            return None;
        }
        let next = |p: usize| (p + 1) % n;
        // R-I: the two visits of a crossing are consecutive (cyclically).
        for p in 0..n {
            if self.code[p].crossing == self.code[next(p)].crossing {
                return Some(self.without(&[self.code[p].crossing]));
            }
        }
        // R-II: crossings a, b consecutive in two places, over at both in one, under at both in the
        // other, with opposite signs.
        let pos = self.positions();
        for p in 0..n {
            let (va, vb) = (self.code[p], self.code[next(p)]);
            let (a, b) = (va.crossing, vb.crossing);
            if va.over != vb.over || self.signs[a] == self.signs[b] {
                continue;
            }
            let other = |c: usize, here: usize| if pos[c][0] == here { pos[c][1] } else { pos[c][0] };
            let (pa, pb) = (other(a, p), other(b, next(p)));
            if next(pa) == pb || next(pb) == pa {
                return Some(self.without(&[a, b]));
            }
        }
        None
    }

    /// The diagram after Reidemeister I and II moves until none applies (see the module
    /// documentation). The same knot, with fewer crossings.
    pub fn reduced(&self) -> Self {
        let mut d = self.clone();
        while let Some(smaller) = d.reduce_once() {
            d = smaller;
        }
        d
    }

    /// The colouring matrix: a row per crossing, a column per arc (arc k runs from the k-th
    /// under-visit along the code to the next one).
    fn colouring_matrix(&self) -> Vec<Vec<i64>> {
        let n = self.signs.len();
        let mut arc_of_position = vec![0usize; self.code.len()];
        let mut under_arcs = vec![(0usize, 0usize); n]; // (incoming, outgoing) at each crossing
        let unders = self.code.iter().filter(|v| !v.over).count();
        let mut arc = unders.saturating_sub(1); // before the first under-visit: the last arc
        let mut k = 0;
        for (p, v) in self.code.iter().enumerate() {
            if !v.over {
                under_arcs[v.crossing] = (arc, k);
                arc = k;
                k += 1;
            }
            arc_of_position[p] = arc;
        }
        let mut m = vec![vec![0i64; n]; n];
        for (p, v) in self.code.iter().enumerate() {
            if v.over {
                m[v.crossing][arc_of_position[p]] += 2;
            }
        }
        for (c, &(incoming, outgoing)) in under_arcs.iter().enumerate() {
            m[c][incoming] -= 1;
            m[c][outgoing] -= 1;
        }
        m
    }

    /// The knot determinant of the diagram (see the module documentation).
    pub fn determinant(&self) -> Determinant {
        let n = self.signs.len();
        if n <= 1 {
            return Determinant {
                exact: Some(1),
                knotted: false,
            };
        }
        let m = self.colouring_matrix();
        let minor: Vec<Vec<i64>> = m[1..].iter().map(|row| row[1..].to_vec()).collect();
        let r1 = det_mod(&minor, P1);
        let r2 = det_mod(&minor, P2);
        // |det| <= sqrt(6)^(n-1) by Hadamard (each row has norm at most sqrt(6)); exact below P1·P2/2.
        if n - 1 <= MAX_EXACT_ORDER {
            let value = crt_abs(r1, r2);
            Determinant {
                exact: Some(value),
                knotted: value % 2 == 1 && value > 1,
            }
        } else {
            let unit = |r: u64, p: u64| r == 1 || r == p - 1;
            Determinant {
                exact: None,
                knotted: !((unit(r1, P1) && unit(r2, P2)) || (r1 == 0 && r2 == 0)),
            }
        }
    }
}

/// A diagram's knot determinant, as far as it could be computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Determinant {
    /// `|Δ(−1)|`, when it is known exactly.
    pub exact: Option<u128>,
    /// Whether the determinant shows the curve knotted (odd and greater than 1; when not exact:
    /// neither ±1 nor 0 modulo the primes).
    pub knotted: bool,
}

const P1: u64 = (1 << 61) - 1;
const P2: u64 = (1 << 62) - 57;
/// Largest minor order whose determinant's absolute value, at most 6^(order/2), is below P1·P2/2.
const MAX_EXACT_ORDER: usize = 94;

fn mul_mod(a: u64, b: u64, p: u64) -> u64 {
    ((u128::from(a) * u128::from(b)) % u128::from(p)) as u64
}

fn pow_mod(mut a: u64, mut e: u64, p: u64) -> u64 {
    let mut r = 1;
    while e > 0 {
        if e & 1 == 1 {
            r = mul_mod(r, a, p);
        }
        a = mul_mod(a, a, p);
        e >>= 1;
    }
    r
}

/// Determinant of a square integer matrix modulo the prime `p`, by Gaussian elimination.
fn det_mod(m: &[Vec<i64>], p: u64) -> u64 {
    let n = m.len();
    let mut a: Vec<Vec<u64>> = m
        .iter()
        .map(|row| row.iter().map(|&v| v.rem_euclid(p as i64) as u64).collect())
        .collect();
    let mut det = 1u64;
    for col in 0..n {
        let Some(pivot) = (col..n).find(|&r| a[r][col] != 0) else {
            return 0;
        };
        if pivot != col {
            a.swap(pivot, col);
            det = (p - det) % p;
        }
        det = mul_mod(det, a[col][col], p);
        let inv = pow_mod(a[col][col], p - 2, p);
        let (upper, lower) = a.split_at_mut(col + 1);
        let pivot_row = &upper[col];
        for row in lower {
            if row[col] == 0 {
                continue;
            }
            let f = mul_mod(row[col], inv, p);
            for (x, &y) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                *x = (*x + p - mul_mod(f, y, p)) % p;
            }
        }
    }
    det
}

/// The absolute value of the integer in (−P1·P2/2, P1·P2/2] with the given residues.
fn crt_abs(r1: u64, r2: u64) -> u128 {
    let inv = pow_mod(P1 % P2, P2 - 2, P2);
    let diff = (r2 % P2 + P2 - r1 % P2) % P2;
    let k = mul_mod(diff, inv, P2);
    let modulus = u128::from(P1) * u128::from(P2);
    let x = u128::from(r1) + u128::from(P1) * u128::from(k);
    if x > modulus / 2 { modulus - x } else { x }
}

#[cfg(test)]
mod tests;
