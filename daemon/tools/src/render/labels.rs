//! Placing labels next to their objects without covering other objects or labels: a greedy
//! search over a few candidate spots around each object, nearest first.

use super::draw::Px;

/// An axis-aligned pixel box, corners inclusive: (top left, bottom right).
pub type PxBox = (Px, Px);

pub fn overlap(a: PxBox, b: PxBox) -> bool {
    a.0.0 <= b.1.0 && b.0.0 <= a.1.0 && a.0.1 <= b.1.1 && b.0.1 <= a.1.1
}

/// Area of the intersection of two boxes, in pixels.
fn overlap_area(a: PxBox, b: PxBox) -> i64 {
    let w = (a.1.0.min(b.1.0) - a.0.0.max(b.0.0) + 1).max(0) as i64;
    let h = (a.1.1.min(b.1.1) - a.0.1.max(b.0.1) + 1).max(0) as i64;
    w * h
}

/// For each object box `objects[i]`, a label box of `sizes[i]` (w, h) placed beside it: the
/// candidate spot (above, below, right, left, diagonals, then farther out) covering the least
/// of the other objects, the labels already placed and the area outside `bounds`; ties go to
/// the nearer spot. Objects are served in the order given, so put the important ones first.
pub fn place(objects: &[PxBox], sizes: &[(i32, i32)], bounds: PxBox) -> Vec<PxBox> {
    let mut placed: Vec<PxBox> = Vec::with_capacity(objects.len());
    for (i, (&obj, &size)) in objects.iter().zip(sizes).enumerate() {
        let others = objects
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, &o)| o);
        let chosen = search(obj, size, false, others.collect(), &placed, bounds);
        placed.push(chosen);
    }
    placed
}

/// Labels centred on `points` where that covers nothing in `obstacles` or the labels already
/// placed, else moved to the best spot around the point, as [`place`] does.
pub fn place_over(
    points: &[Px],
    sizes: &[(i32, i32)],
    bounds: PxBox,
    obstacles: &[PxBox],
) -> Vec<PxBox> {
    let mut placed: Vec<PxBox> = Vec::with_capacity(points.len());
    for (&p, &size) in points.iter().zip(sizes) {
        let chosen = search((p, p), size, true, obstacles.to_vec(), &placed, bounds);
        placed.push(chosen);
    }
    placed
}

fn search(
    obj: PxBox,
    (w, h): (i32, i32),
    centre_first: bool,
    obstacles: Vec<PxBox>,
    placed: &[PxBox],
    bounds: PxBox,
) -> PxBox {
    let ((x0, y0), (x1, y1)) = obj;
    let (cx, cy) = ((x0 + x1) / 2, (y0 + y1) / 2);
    let gap = 3;
    let cost_of = |b: PxBox| -> i64 {
        let on_obstacles: i64 = obstacles.iter().map(|&o| overlap_area(b, o)).sum();
        let on_labels: i64 = placed.iter().map(|&p| 4 * overlap_area(b, p)).sum();
        let outside = w as i64 * h as i64 - overlap_area(b, bounds);
        on_obstacles + on_labels + outside
    };
    let at = |tx: i32, ty: i32| ((tx, ty), (tx + w - 1, ty + h - 1));
    let mut best: Option<(i64, PxBox)> = None;
    let mut consider = |b: PxBox| {
        let cost = cost_of(b);
        if best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, b));
        }
        cost == 0
    };
    if centre_first && consider(at(cx - w / 2, cy - h / 2)) {
        return at(cx - w / 2, cy - h / 2);
    }
    for ring in 0..3 {
        let far = ring * (h + gap);
        let spots = [
            (cx - w / 2, y0 - gap - h - far),
            (cx - w / 2, y1 + gap + far),
            (x1 + gap + far, cy - h / 2),
            (x0 - gap - w - far, cy - h / 2),
            (x1 + gap + far, y0 - gap - h - far),
            (x0 - gap - w - far, y0 - gap - h - far),
            (x1 + gap + far, y1 + gap + far),
            (x0 - gap - w - far, y1 + gap + far),
        ];
        for (tx, ty) in spots {
            if consider(at(tx, ty)) {
                return at(tx, ty);
            }
        }
    }
    best.map_or(at(cx, cy), |(_, b)| b)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOUNDS: PxBox = ((0, 0), (999, 999));

    #[test]
    fn a_lone_label_goes_right_above_its_object() {
        let got = place(&[((100, 100), (139, 119))], &[(30, 10)], BOUNDS);
        assert_eq!(got, vec![((104, 87), (133, 96))]);
    }

    #[test]
    fn labels_avoid_neighbours_and_each_other() {
        // Two cars stacked tightly: the lower one's "above" spot would cover the upper car.
        let objects = [((100, 100), (139, 119)), ((100, 122), (139, 141))];
        let got = place(&objects, &[(30, 10), (30, 10)], BOUNDS);
        for (i, &l) in got.iter().enumerate() {
            for (j, &o) in objects.iter().enumerate() {
                assert!(!overlap(l, o), "label {i} covers object {j}");
            }
        }
        assert!(!overlap(got[0], got[1]));
    }

    #[test]
    fn labels_over_points_sit_centred_unless_blocked() {
        let free = place_over(&[(500, 500)], &[(20, 10)], BOUNDS, &[]);
        assert_eq!(free, vec![((490, 495), (509, 504))]);
        let car = ((480, 490), (520, 510));
        let moved = place_over(&[(500, 500)], &[(20, 10)], BOUNDS, &[car]);
        assert!(!overlap(moved[0], car), "{moved:?}");
    }

    #[test]
    fn labels_stay_inside_the_picture() {
        let got = place(&[((0, 0), (20, 10))], &[(30, 10)], BOUNDS);
        let ((x0, y0), _) = got[0];
        assert!(x0 >= 0 && y0 >= 0, "{got:?}");
    }
}
