//! The road around a route: its outer boundaries (the route's lanelets with
//! their side-by-side road neighbours, in either driving direction) and the
//! drivable area (the union of all road lanelets).
//!
//! Neighbours are found through shared bound node sequences, the Lanelet2
//! convention: a lanelet whose right bound is this lanelet's left bound is
//! the adjacent lane in the same direction; one whose left bound is this left
//! bound reversed is the opposing lane.
use super::{Lanelet, LaneletMap, MapError};
use crate::geometry::{Polyline, Vec2};

/// Road boundaries along a route.
#[derive(Debug, Clone)]
pub struct RoadBoundaries {
    /// Leftmost road edge, in driving direction.
    pub left: Polyline,
    /// Rightmost road edge, in driving direction.
    pub right: Polyline,
}

fn is_road(l: &Lanelet) -> bool {
    l.subtype == "road" || l.subtype == "highway"
}

impl LaneletMap {
    /// The outermost road edge on one side of lanelet `id`, as node ids in
    /// driving direction of `id`.
    fn outer_edge(&self, id: i64, left_side: bool) -> Vec<i64> {
        let l = &self.lanelets[&id];
        let mut edge = if left_side {
            l.left_nodes.clone()
        } else {
            l.right_nodes.clone()
        };
        let mut seen = vec![id];
        loop {
            let rev: Vec<i64> = edge.iter().rev().copied().collect();
            let next = self.lanelets.values().find(|m| {
                !seen.contains(&m.id)
                    && is_road(m)
                    && if left_side {
                        m.right_nodes == edge || m.left_nodes == rev
                    } else {
                        m.left_nodes == edge || m.right_nodes == rev
                    }
            });
            let Some(m) = next else { return edge };
            seen.push(m.id);
            edge = match (left_side, m.right_nodes == edge || m.left_nodes == edge) {
                // Same direction: continue with its far bound.
                (true, true) => m.left_nodes.clone(),
                (false, true) => m.right_nodes.clone(),
                // Opposing lane: its far bound, reversed into our direction.
                (true, false) => m.right_nodes.iter().rev().copied().collect(),
                (false, false) => m.left_nodes.iter().rev().copied().collect(),
            };
        }
    }

    /// The road boundaries along `route` (lanelet ids in driving order).
    pub fn road_boundaries(&self, route: &[i64]) -> Result<RoadBoundaries, MapError> {
        let mut left = Vec::new();
        let mut right = Vec::new();
        for id in route {
            if !self.lanelets.contains_key(id) {
                return Err(MapError::Route(format!("lanelet {id} is not in the map")));
            }
            for (side, out) in [(true, &mut left), (false, &mut right)] {
                for n in self.outer_edge(*id, side) {
                    out.push(self.nodes[&n]);
                }
            }
        }
        let poly = |pts: Vec<Vec2>| Polyline::new(pts).map_err(|_| MapError::Route("route has no length".into()));
        Ok(RoadBoundaries {
            left: poly(left)?,
            right: poly(right)?,
        })
    }

    /// The bounds of `route`'s own lanelets (no neighbours): the lane the
    /// route keeps to.
    pub fn lane_boundaries(&self, route: &[i64]) -> Result<RoadBoundaries, MapError> {
        let (mut left, mut right) = (Vec::new(), Vec::new());
        for id in route {
            let l = self
                .lanelets
                .get(id)
                .ok_or_else(|| MapError::Route(format!("lanelet {id} is not in the map")))?;
            left.extend(l.left_nodes.iter().map(|n| self.nodes[n]));
            right.extend(l.right_nodes.iter().map(|n| self.nodes[n]));
        }
        let poly = |pts: Vec<Vec2>| Polyline::new(pts).map_err(|_| MapError::Route("route has no length".into()));
        Ok(RoadBoundaries {
            left: poly(left)?,
            right: poly(right)?,
        })
    }

    /// Whether `p` lies on a road lanelet (the drivable area).
    pub fn is_drivable(&self, p: Vec2) -> bool {
        self.lanelets.values().filter(|l| is_road(l)).any(|l| {
            let poly: Vec<Vec2> = l.left.iter().chain(l.right.iter().rev()).copied().collect();
            point_in_polygon(p, &poly)
        })
    }
}

/// Even-odd point-in-polygon test.
pub fn point_in_polygon(p: Vec2, poly: &[Vec2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// Two opposing lanes sharing the centre line (nodes 4-5), 10 m long.
    const TWO_WAY: &str = r#"<osm>
      <node id="1"><tag k="local_x" v="0"/><tag k="local_y" v="3.5"/></node>
      <node id="2"><tag k="local_x" v="10"/><tag k="local_y" v="3.5"/></node>
      <node id="4"><tag k="local_x" v="0"/><tag k="local_y" v="0"/></node>
      <node id="5"><tag k="local_x" v="10"/><tag k="local_y" v="0"/></node>
      <node id="7"><tag k="local_x" v="0"/><tag k="local_y" v="-3.5"/></node>
      <node id="8"><tag k="local_x" v="10"/><tag k="local_y" v="-3.5"/></node>
      <way id="10"><nd ref="4"/><nd ref="5"/></way>
      <way id="11"><nd ref="7"/><nd ref="8"/></way>
      <way id="12"><nd ref="2"/><nd ref="1"/></way>
      <way id="13"><nd ref="5"/><nd ref="4"/></way>
      <relation id="100"><member type="way" ref="10" role="left"/><member type="way" ref="11" role="right"/><tag k="type" v="lanelet"/><tag k="subtype" v="road"/></relation>
      <relation id="200"><member type="way" ref="12" role="right"/><member type="way" ref="13" role="left"/><tag k="type" v="lanelet"/><tag k="subtype" v="road"/></relation>
    </osm>"#;

    #[test]
    fn boundaries_include_the_opposing_lane() {
        let m = LaneletMap::parse(TWO_WAY, Path::new("t.osm"), None).unwrap();
        let lane = m.lane_boundaries(&[100]).unwrap();
        assert!(
            lane.left.points().iter().all(|p| p.y.abs() < 1e-9),
            "the lane alone: {:?}",
            lane.left
        );
        assert!(lane.right.points().iter().all(|p| (p.y + 3.5).abs() < 1e-9));
        let b = m.road_boundaries(&[100]).unwrap();
        assert!(b.left.points().iter().all(|p| (p.y - 3.5).abs() < 1e-9), "{:?}", b.left);
        assert!(b.right.points().iter().all(|p| (p.y + 3.5).abs() < 1e-9));
        assert!(b.left.points()[0].x < 1e-9, "oriented in driving direction");
        assert!(m.is_drivable(Vec2::new(5.0, 2.0)) && m.is_drivable(Vec2::new(5.0, -2.0)));
        assert!(!m.is_drivable(Vec2::new(5.0, 4.0)));
    }
}
