//! Lanelet2 maps from OSM XML: nodes, ways and `type=lanelet` relations,
//! projected to a local metric frame, with centrelines and a reference path
//! along a route of successive lanelets.
//!
//! Coordinates: nodes with `local_x`/`local_y` tags (metres) are used as they
//! are; otherwise `lat`/`lon` (WGS84) are projected to a local east-north
//! frame tangent at the origin (the `origin` argument, else the first node),
//! exactly through ECEF, at the height of the node's `ele` tag (else zero):
//! GeographicLib's `LocalCartesian` in its order of operations, so the same
//! coordinates as Lanelet2's `LocalCartesianProjector`, bit for bit. Lanelet
//! bounds are oriented as Lanelet2's loader orients them
//! ([`centerline::align`]), whichever way the ways are drawn.
//!
//! Areas keep their outer rings and subtype, regulatory elements their
//! members; [`road`] builds road boundaries and the drivable area.
//! Limits: inner rings of areas are ignored; regulatory elements are not
//! interpreted (no traffic rules in the simulator yet).
pub mod centerline;
pub mod road;

pub use road::{point_in_polygon, RoadBoundaries};

use crate::geometry::{Polyline, Vec2};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

/// A map that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The file could not be read.
    #[error("{path}: cannot read map: {source}")]
    Read {
        /// File path.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The file is not well-formed XML.
    #[error("{path}: invalid XML: {message}")]
    Xml {
        /// File path.
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// An element is missing data or refers to something absent.
    #[error("{path}: {what}")]
    Invalid {
        /// File path.
        path: PathBuf,
        /// What is wrong, naming the element id.
        what: String,
    },
    /// The requested route is not a chain of successive lanelets.
    #[error("route: {0}")]
    Route(String),
}

/// Joins way node lists into rings: ways that share end nodes are chained
/// (reversed where needed), the OSM multipolygon convention.
fn join_rings(mut ways: Vec<Vec<i64>>) -> Vec<Vec<i64>> {
    let mut rings = Vec::new();
    while let Some(mut ring) = (!ways.is_empty()).then(|| ways.remove(0)) {
        while ring.len() > 1 && ring.first() != ring.last() {
            let end = *ring.last().unwrap();
            let Some(i) = ways
                .iter()
                .position(|w| w.first() == Some(&end) || w.last() == Some(&end))
            else {
                break;
            };
            let mut w = ways.remove(i);
            if w.first() != Some(&end) {
                w.reverse();
            }
            ring.extend_from_slice(&w[1..]);
        }
        if ring.len() > 1 && ring.first() == ring.last() {
            ring.pop();
        }
        rings.push(ring);
    }
    rings
}

/// Geodetic origin of the local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoOrigin {
    /// Latitude in degrees.
    pub lat_deg: f64,
    /// Longitude in degrees.
    pub lon_deg: f64,
}

/// One lanelet: a left and a right bound oriented in the driving direction.
#[derive(Debug, Clone)]
pub struct Lanelet {
    /// Relation id.
    pub id: i64,
    /// Left bound node ids, in driving direction.
    pub left_nodes: Vec<i64>,
    /// Right bound node ids, in driving direction.
    pub right_nodes: Vec<i64>,
    /// Left bound geometry.
    pub left: Vec<Vec2>,
    /// Right bound geometry.
    pub right: Vec<Vec2>,
    /// `subtype` tag (road, crosswalk, walkway, ...).
    pub subtype: String,
    /// `one_way` tag (defaults to yes for roads).
    pub one_way: bool,
    /// Regulatory elements this lanelet refers to (relation ids).
    pub regulatory_elements: Vec<i64>,
}

/// An area (`type=multipolygon`): parking, building, vegetation, ...
#[derive(Debug, Clone)]
pub struct Area {
    /// Relation id.
    pub id: i64,
    /// `subtype` tag.
    pub subtype: String,
    /// Outer ring(s), one polygon per `outer` way chain.
    pub outer: Vec<Vec<Vec2>>,
}

/// A regulatory element (`type=regulatory_element`): traffic sign, light,
/// right of way, speed limit, ...
#[derive(Debug, Clone)]
pub struct RegulatoryElement {
    /// Relation id.
    pub id: i64,
    /// `subtype` tag.
    pub subtype: String,
    /// Members as (role, element type, id), in file order.
    pub members: Vec<(String, String, i64)>,
}

impl Lanelet {
    /// Centreline, computed like Lanelet2 computes it (see [`centerline`]).
    pub fn centerline(&self) -> Vec<Vec2> {
        centerline::compute(&self.left, &self.right)
    }
}

/// A loaded Lanelet2 map.
#[derive(Debug, Clone)]
pub struct LaneletMap {
    /// Source file.
    pub path: PathBuf,
    /// Lanelets by id.
    pub lanelets: BTreeMap<i64, Lanelet>,
    /// Node positions in the local frame.
    pub nodes: BTreeMap<i64, Vec2>,
    /// Areas by id.
    pub areas: BTreeMap<i64, Area>,
    /// Regulatory elements by id.
    pub regulatory_elements: BTreeMap<i64, RegulatoryElement>,
    /// Number of `type=multipolygon` area relations.
    pub area_count: usize,
    /// Number of `type=regulatory_element` relations.
    pub regulatory_element_count: usize,
    /// Origin used for lat/lon projection, if any node was geodetic.
    pub origin: Option<GeoOrigin>,
}

const WGS84_A: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;
const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);
const WGS84_E2M: f64 = (1.0 - WGS84_F) * (1.0 - WGS84_F);

/// Sine and cosine of `x` degrees, reduced exactly to ±45° before the
/// conversion to radians, as GeographicLib's `Math::sincosd` does.
fn sincosd(x: f64) -> (f64, f64) {
    // remquo(x, 90): exact remainder, quotient rounded to nearest, ties to even.
    let mut q = (x / 90.0).round_ties_even();
    let mut r = x - q * 90.0;
    if r > 45.0 || (r == 45.0 && q % 2.0 != 0.0) {
        r -= 90.0;
        q += 1.0;
    } else if r < -45.0 || (r == -45.0 && q % 2.0 != 0.0) {
        r += 90.0;
        q -= 1.0;
    }
    let r = r * (std::f64::consts::PI / 180.0);
    let (s, c) = (r.sin(), r.cos());
    let (sin, cos) = match (q as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    };
    (if sin == 0.0 { sin.copysign(x) } else { sin }, cos + 0.0)
}

/// Geocentric (ECEF) coordinates and the (sin, cos) of latitude and longitude,
/// in GeographicLib's `Geocentric::Forward` order of operations.
fn ecef(lat_deg: f64, lon_deg: f64, h: f64) -> ([f64; 3], [f64; 4]) {
    let (sphi, cphi) = sincosd(lat_deg);
    let (slam, clam) = sincosd(lon_deg);
    let n = WGS84_A / (1.0 - WGS84_E2 * (sphi * sphi)).sqrt();
    let z = (WGS84_E2M * n + h) * sphi;
    let x = (n + h) * cphi;
    ([x * clam, x * slam, z], [sphi, cphi, slam, clam])
}

/// Projects WGS84 latitude/longitude to east/north metres about `origin`
/// (height zero), through ECEF.
pub fn project_enu(origin: GeoOrigin, lat_deg: f64, lon_deg: f64) -> Vec2 {
    project_enu_at(origin, lat_deg, lon_deg, 0.0)
}

/// [`project_enu`] for a point `height_m` above the ellipsoid (the origin at
/// height zero). Bit for bit what GeographicLib's `LocalCartesian::Forward`
/// gives (the projection of Lanelet2's `LocalCartesianProjector`).
pub fn project_enu_at(origin: GeoOrigin, lat_deg: f64, lon_deg: f64, height_m: f64) -> Vec2 {
    let (o, [sphi, cphi, slam, clam]) = ecef(origin.lat_deg, origin.lon_deg, 0.0);
    let (p, _) = ecef(lat_deg, lon_deg, height_m);
    let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
    let east = -slam * d[0] + clam * d[1];
    let north = -clam * sphi * d[0] + -slam * sphi * d[1] + cphi * d[2];
    Vec2::new(east, north)
}

impl LaneletMap {
    /// Loads an OSM file. `origin` overrides the projection origin.
    pub fn load(path: &Path, origin: Option<GeoOrigin>) -> Result<Self, MapError> {
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path, origin)
    }

    /// Parses OSM text; `path` is only used in errors.
    pub fn parse(text: &str, path: &Path, origin: Option<GeoOrigin>) -> Result<Self, MapError> {
        let invalid = |what: String| MapError::Invalid {
            path: path.to_owned(),
            what,
        };
        let doc = roxmltree::Document::parse(text).map_err(|e| MapError::Xml {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let tag = |n: roxmltree::Node, k: &str| -> Option<String> {
            n.children()
                .filter(|c| c.has_tag_name("tag"))
                .find(|c| c.attribute("k") == Some(k))
                .and_then(|c| c.attribute("v").map(str::to_owned))
        };
        let num = |n: roxmltree::Node, a: &str| -> Option<f64> { n.attribute(a).and_then(|v| v.trim().parse().ok()) };

        let mut origin = origin;
        let mut used_geo = false;
        let mut nodes: BTreeMap<i64, Vec2> = BTreeMap::new();
        for n in doc.descendants().filter(|n| n.has_tag_name("node")) {
            let id: i64 = n
                .attribute("id")
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| invalid("node without a numeric id".into()))?;
            let local = match (tag(n, "local_x"), tag(n, "local_y")) {
                (Some(x), Some(y)) => match (x.parse::<f64>(), y.parse::<f64>()) {
                    (Ok(x), Ok(y)) => Some(Vec2::new(x, y)),
                    _ => return Err(invalid(format!("node {id}: local_x/local_y are not numbers"))),
                },
                _ => None,
            };
            let p = match local {
                Some(p) => p,
                None => {
                    let (Some(lat), Some(lon)) = (num(n, "lat"), num(n, "lon")) else {
                        return Err(invalid(format!("node {id}: neither local_x/local_y nor lat/lon")));
                    };
                    let o = *origin.get_or_insert(GeoOrigin {
                        lat_deg: lat,
                        lon_deg: lon,
                    });
                    used_geo = true;
                    let ele = tag(n, "ele").and_then(|v| v.trim().parse().ok()).unwrap_or(0.0);
                    project_enu_at(o, lat, lon, ele)
                }
            };
            nodes.insert(id, p);
        }

        let mut ways: HashMap<i64, Vec<i64>> = HashMap::new();
        for w in doc.descendants().filter(|n| n.has_tag_name("way")) {
            let id: i64 = w
                .attribute("id")
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| invalid("way without a numeric id".into()))?;
            let refs: Vec<i64> = w
                .children()
                .filter(|c| c.has_tag_name("nd"))
                .filter_map(|c| c.attribute("ref").and_then(|r| r.parse().ok()))
                .collect();
            ways.insert(id, refs);
        }

        let mut lanelets = BTreeMap::new();
        let (mut area_count, mut regulatory_element_count) = (0, 0);
        let mut areas = BTreeMap::new();
        let mut regulatory_elements = BTreeMap::new();
        for r in doc.descendants().filter(|n| n.has_tag_name("relation")) {
            let id: i64 = r
                .attribute("id")
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| invalid("relation without a numeric id".into()))?;
            match tag(r, "type").as_deref() {
                Some("lanelet") => {}
                Some("multipolygon") => {
                    area_count += 1;
                    let outer_ways: Vec<Vec<i64>> = r
                        .children()
                        .filter(|c| c.has_tag_name("member") && c.attribute("role") == Some("outer"))
                        .filter_map(|c| c.attribute("ref").and_then(|v| v.parse::<i64>().ok()))
                        .filter_map(|w| ways.get(&w).cloned())
                        .collect();
                    let outer = join_rings(outer_ways)
                        .into_iter()
                        .map(|ring| ring.iter().filter_map(|n| nodes.get(n).copied()).collect::<Vec<_>>())
                        .filter(|ring| ring.len() >= 3)
                        .collect();
                    let subtype = tag(r, "subtype").unwrap_or_default();
                    areas.insert(id, Area { id, subtype, outer });
                    continue;
                }
                Some("regulatory_element") => {
                    regulatory_element_count += 1;
                    let members = r
                        .children()
                        .filter(|c| c.has_tag_name("member"))
                        .filter_map(|c| {
                            Some((
                                c.attribute("role")?.to_owned(),
                                c.attribute("type")?.to_owned(),
                                c.attribute("ref")?.parse().ok()?,
                            ))
                        })
                        .collect();
                    let subtype = tag(r, "subtype").unwrap_or_default();
                    regulatory_elements.insert(id, RegulatoryElement { id, subtype, members });
                    continue;
                }
                _ => continue,
            }
            let member = |role: &str| -> Option<i64> {
                r.children()
                    .filter(|c| c.has_tag_name("member"))
                    .find(|c| c.attribute("role") == Some(role) && c.attribute("type") == Some("way"))
                    .and_then(|c| c.attribute("ref").and_then(|v| v.parse().ok()))
            };
            let bound = |role: &str| -> Result<Vec<i64>, MapError> {
                let wid = member(role).ok_or_else(|| invalid(format!("lanelet {id}: no {role} bound")))?;
                let refs = ways
                    .get(&wid)
                    .ok_or_else(|| invalid(format!("lanelet {id}: {role} bound way {wid} not in the map")))?;
                if refs.len() < 2 {
                    return Err(invalid(format!(
                        "lanelet {id}: {role} bound way {wid} has fewer than 2 nodes"
                    )));
                }
                Ok(refs.clone())
            };
            let mut left_nodes = bound("left")?;
            let mut right_nodes = bound("right")?;
            let pts = |ids: &[i64]| -> Result<Vec<Vec2>, MapError> {
                ids.iter()
                    .map(|n| {
                        nodes
                            .get(n)
                            .copied()
                            .ok_or_else(|| invalid(format!("lanelet {id}: node {n} not in the map")))
                    })
                    .collect()
            };
            let mut left = pts(&left_nodes)?;
            let mut right = pts(&right_nodes)?;
            // Orient both bounds in the driving direction (left bound on the
            // left), whichever way the ways are drawn, as Lanelet2 does.
            let (reverse_left, reverse_right) = centerline::align(&left, &right);
            if reverse_left {
                left.reverse();
                left_nodes.reverse();
            }
            if reverse_right {
                right.reverse();
                right_nodes.reverse();
            }
            let subtype = tag(r, "subtype").unwrap_or_else(|| "road".into());
            let one_way = tag(r, "one_way").map(|v| v != "no").unwrap_or(true);
            let regs = r
                .children()
                .filter(|c| c.has_tag_name("member") && c.attribute("role") == Some("regulatory_element"))
                .filter_map(|c| c.attribute("ref").and_then(|v| v.parse().ok()))
                .collect();
            lanelets.insert(
                id,
                Lanelet {
                    id,
                    left_nodes,
                    right_nodes,
                    left,
                    right,
                    subtype,
                    one_way,
                    regulatory_elements: regs,
                },
            );
        }
        Ok(Self {
            path: path.to_owned(),
            lanelets,
            nodes,
            areas,
            regulatory_elements,
            area_count,
            regulatory_element_count,
            origin: if used_geo { origin } else { None },
        })
    }

    /// Lanelets that directly follow `id` (bounds continue at shared nodes).
    pub fn successors(&self, id: i64) -> Vec<i64> {
        let Some(a) = self.lanelets.get(&id) else {
            return Vec::new();
        };
        let (al, ar) = (*a.left_nodes.last().unwrap(), *a.right_nodes.last().unwrap());
        self.lanelets
            .values()
            .filter(|b| b.id != id && b.left_nodes[0] == al && b.right_nodes[0] == ar)
            .map(|b| b.id)
            .collect()
    }

    /// The longest chain of successive road lanelets (by centreline length),
    /// the default route when none is configured. Deterministic: ties go to
    /// the smaller lanelet ids.
    pub fn longest_route(&self) -> Vec<i64> {
        let len: HashMap<i64, f64> = self
            .lanelets
            .values()
            .map(|l| (l.id, Polyline::new(l.centerline()).map(|p| p.length()).unwrap_or(0.0)))
            .collect();
        let succ: HashMap<i64, Vec<i64>> = self.lanelets.keys().map(|&id| (id, self.successors(id))).collect();
        let mut best: (f64, Vec<i64>) = (0.0, Vec::new());
        for &start in self.lanelets.keys().filter(|id| self.lanelets[id].subtype == "road") {
            // Depth-first over simple paths, bounded to keep large maps cheap.
            let mut stack = vec![(vec![start], len[&start])];
            let mut expanded = 0usize;
            while let Some((path, l)) = stack.pop() {
                expanded += 1;
                if l > best.0 + 1e-9 {
                    best = (l, path.clone());
                }
                if expanded > 20_000 {
                    break;
                }
                let last = *path.last().unwrap();
                let seen: HashSet<i64> = path.iter().copied().collect();
                for &n in succ[&last].iter().rev() {
                    if !seen.contains(&n) && self.lanelets[&n].subtype == "road" {
                        let mut p = path.clone();
                        p.push(n);
                        stack.push((p, l + len[&n]));
                    }
                }
            }
        }
        best.1
    }

    /// The route to drive and its reference path: `route` when given, else
    /// the [longest chain](Self::longest_route) of road lanelets.
    pub fn route_or_longest(&self, route: &[i64]) -> Result<(Vec<i64>, Polyline), MapError> {
        let route = if route.is_empty() {
            self.longest_route()
        } else {
            route.to_vec()
        };
        if route.is_empty() {
            return Err(MapError::Route(format!(
                "{}: no road lanelet to drive on",
                self.path.display()
            )));
        }
        let path = self.reference_path(&route)?;
        Ok((route, path))
    }

    /// The reference path along `route` (lanelet ids in driving order), the
    /// concatenated centrelines.
    pub fn reference_path(&self, route: &[i64]) -> Result<Polyline, MapError> {
        let mut pts = Vec::new();
        for (i, id) in route.iter().enumerate() {
            let l = self
                .lanelets
                .get(id)
                .ok_or_else(|| MapError::Route(format!("lanelet {id} is not in the map")))?;
            if i > 0 && !self.successors(route[i - 1]).contains(id) {
                return Err(MapError::Route(format!(
                    "lanelet {id} does not follow lanelet {}",
                    route[i - 1]
                )));
            }
            pts.extend(l.centerline());
        }
        Polyline::new(pts).map_err(|_| MapError::Route("route has no length".into()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TRACK: &str = r#"<osm>
      <node id="1"><tag k="local_x" v="0"/><tag k="local_y" v="1.75"/></node>
      <node id="2"><tag k="local_x" v="10"/><tag k="local_y" v="1.75"/></node>
      <node id="3"><tag k="local_x" v="20"/><tag k="local_y" v="1.75"/></node>
      <node id="4"><tag k="local_x" v="0"/><tag k="local_y" v="-1.75"/></node>
      <node id="5"><tag k="local_x" v="10"/><tag k="local_y" v="-1.75"/></node>
      <node id="6"><tag k="local_x" v="20"/><tag k="local_y" v="-1.75"/></node>
      <way id="10"><nd ref="1"/><nd ref="2"/></way>
      <way id="11"><nd ref="5"/><nd ref="4"/></way>
      <way id="12"><nd ref="2"/><nd ref="3"/></way>
      <way id="13"><nd ref="5"/><nd ref="6"/></way>
      <relation id="100"><member type="way" ref="10" role="left"/><member type="way" ref="11" role="right"/><tag k="type" v="lanelet"/><tag k="subtype" v="road"/></relation>
      <relation id="101"><member type="way" ref="12" role="left"/><member type="way" ref="13" role="right"/><tag k="type" v="lanelet"/><tag k="subtype" v="road"/></relation>
    </osm>"#;

    #[test]
    fn loads_local_map_orients_bounds_and_routes() {
        let m = LaneletMap::parse(TRACK, Path::new("t.osm"), None).unwrap();
        assert_eq!(m.lanelets.len(), 2);
        assert_eq!(m.lanelets[&100].right_nodes, vec![4, 5], "right bound reversed");
        assert_eq!(m.successors(100), vec![101]);
        assert_eq!(m.longest_route(), vec![100, 101]);
        let path = m.reference_path(&[100, 101]).unwrap();
        assert!((path.length() - 20.0).abs() < 1e-9);
        assert!(path.points().iter().all(|p| p.y.abs() < 1e-9));
        assert!(m.reference_path(&[101, 100]).is_err());
    }

    #[test]
    fn missing_way_names_the_lanelet() {
        let bad = TRACK.replace("ref=\"13\" role", "ref=\"99\" role");
        let err = LaneletMap::parse(&bad, Path::new("t.osm"), None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("lanelet 101") && err.contains("99"), "{err}");
    }

    #[test]
    fn enu_projection_is_metric() {
        let o = GeoOrigin {
            lat_deg: 49.0,
            lon_deg: 8.4,
        };
        let p = project_enu(o, 49.0 + 1.0 / 60.0, 8.4);
        // One arc minute of latitude at 49°N is about 1853 m.
        assert!((p.y - 1853.0).abs() < 2.0 && p.x.abs() < 0.01, "{p:?}");
    }

    #[test]
    #[cfg_attr(
        not(shared_data),
        ignore = "needs ../shared/data/maps/lanelet2_mapping_example.osm (or $TANDEM_SHARED_DATA)"
    )]
    fn loads_the_lanelet2_mapping_example() {
        #[cfg(shared_data)]
        let path = Path::new(env!("TANDEM_SHARED_MAP"));
        #[cfg(not(shared_data))]
        let path = Path::new("absent");
        let m = LaneletMap::load(path, None).unwrap();
        assert_eq!(m.lanelets.len(), 371);
        assert_eq!(m.area_count, 76);
        assert_eq!(m.regulatory_element_count, 9);
        assert_eq!(m.areas.len(), 76);
        assert!(
            m.areas.values().all(|a| !a.outer.is_empty()),
            "every area has an outer ring"
        );
        let referenced: usize = m.lanelets.values().map(|l| l.regulatory_elements.len()).sum();
        assert!(referenced > 0, "lanelets refer to regulatory elements");
        assert!(m.regulatory_elements.values().all(|r| !r.members.is_empty()));
        let o = m.origin.expect("a lat/lon map has a projection origin");
        assert!(
            (o.lat_deg - 49.0).abs() < 0.01 && (o.lon_deg - 8.42).abs() < 0.01,
            "{o:?}"
        );
        // Projected to metres around the origin: the map spans a few hundred metres.
        for l in m.lanelets.values() {
            for p in l.left.iter().chain(&l.right) {
                assert!(
                    p.x.is_finite() && p.y.is_finite() && p.x.abs() < 3500.0 && p.y.abs() < 1100.0,
                    "lanelet {}: {p:?}",
                    l.id
                );
            }
            // Bounds oriented alike: matching ends closer than crossed ends.
            let (l0, l1, r0, r1) = (l.left[0], *l.left.last().unwrap(), l.right[0], *l.right.last().unwrap());
            assert!(
                l0.dist(r0) + l1.dist(r1) <= l0.dist(r1) + l1.dist(r0) + 1e-9,
                "lanelet {} bounds opposed",
                l.id
            );
        }
        let route = m.longest_route();
        let path = m.reference_path(&route).unwrap();
        assert!(
            route.len() > 10 && path.length() > 300.0,
            "{} lanelets, {} m",
            route.len(),
            path.length()
        );
        // Successive lanelets join: each centreline starts where the one
        // before ends (its vertices may lie metres apart on straight bounds).
        for w in route.windows(2) {
            let (a, b) = (m.lanelets[&w[0]].centerline(), m.lanelets[&w[1]].centerline());
            let gap = a.last().unwrap().dist(b[0]);
            assert!(gap < 1e-6, "lanelets {} -> {}: gap {gap} m", w[0], w[1]);
        }
    }
}
