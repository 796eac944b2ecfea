//! Reference positions come from PROJ 9.5 (pyproj 3.7: EPSG:326xx/327xx and the same
//! `+proj=tmerc` strings) and from MGRS strings of the `mgrs` package (GeoTrans), computed
//! once; the tests do not need either.

#![allow(clippy::unwrap_used)]

use super::*;

fn close(p: DVec2, x: f64, y: f64, tol: f64) {
    assert!(
        (p.x - x).abs() < tol && (p.y - y).abs() < tol,
        "{p:?} is not ({x}, {y}) within {tol}"
    );
}

#[test]
fn matches_the_interaction_tools_on_ma() {
    // The INTERACTION tools put MA's first node at UTM-local (949.27, 1049.56); PROJ's
    // EPSG:32631 gives 949.2727, 1049.5593.
    let p = Projector::default().forward(0.00948266565, 0.00851909633);
    close(p, 949.2727, 1049.5593, 0.001);
}

#[test]
fn utm_at_an_origin_matches_proj() {
    // Munich, zone 32 north: EPSG:32632 easting/northing less the origin's.
    let pr = Projector::new(&Projection::Utm {
        origin: (48.137, 11.575),
    });
    close(pr.forward(48.140, 11.580), 360.7593, 345.8787, 0.002);
    close(pr.forward(48.2, 11.7), 9052.6302, 7320.5524, 0.002);
    // Sydney, zone 56 south (EPSG:32756).
    let pr = Projector::with_origin(-33.87, 151.21);
    close(pr.forward(-33.86, 151.22), 905.8500, 1125.0268, 0.002);
}

#[test]
fn a_tmerc_header_is_projected_as_proj_does() {
    let s: ProjectionSetting = "+proj=tmerc +lat_0=48.137 +lon_0=11.575 +k=1 +x_0=0 +y_0=0 \
                                +ellps=WGS84 +units=m +no_defs"
        .parse()
        .unwrap();
    let ProjectionSetting::Tmerc {
        lat0,
        lon0,
        k0,
        x0,
        y0,
    } = s
    else {
        panic!("{s:?}")
    };
    let p = Projection::Tmerc {
        lat0,
        lon0,
        k0,
        x0,
        y0,
    };
    let pr = Projector::new(&p);
    close(pr.forward(48.137, 11.575), 0.0, 0.0, 1e-6);
    close(pr.forward(48.140, 11.580), 372.116124, 333.591141, 1e-4);
    close(pr.forward(48.2, 11.7), 9292.056803, 7012.752954, 1e-4);
    // Scale and false easting/northing as stated.
    let s: ProjectionSetting =
        "+proj=tmerc +lat_0=48.1 +lon_0=11.5 +k=0.9999 +x_0=100 +y_0=-200 +ellps=WGS84"
            .parse()
            .unwrap();
    let pr = Projector::new(&projection_of(&s));
    close(pr.forward(48.140, 11.580), 6053.262385, 4250.356901, 1e-4);
    close(pr.forward(48.2, 11.7), 14965.802128, 10937.553981, 1e-4);
    // PROJ's default scale is 1.
    let s: ProjectionSetting = "+proj=tmerc +lat_0=1 +lon_0=2".parse().unwrap();
    assert!(matches!(s, ProjectionSetting::Tmerc { k0, .. } if k0 == 1.0));
    for bad in [
        "+proj=tmerc +lat_0=1 +lon_0=2 +ellps=bessel",
        "+proj=lcc +lat_1=1",
        "+proj=tmerc +lat_0=1 +lon_0=2 +zone=3",
    ] {
        assert!(bad.parse::<ProjectionSetting>().is_err(), "{bad}");
    }
}

fn projection_of(s: &ProjectionSetting) -> Projection {
    match s {
        ProjectionSetting::Local => Projection::Local,
        other => other
            .fixed_projection()
            .unwrap_or_else(|| panic!("{other:?} resolves only with a map")),
    }
}

#[test]
fn autowares_transverse_mercator_puts_the_origin_at_zero() {
    // Tokyo, k0 0.9996 about the origin's meridian: PROJ's +proj=tmerc with +lat_0/+lon_0 at
    // the origin and +k=0.9996.
    let s: ProjectionSetting = "tmerc:35.68,139.69".parse().unwrap();
    let pr = Projector::new(&projection_of(&s));
    close(pr.forward(35.68, 139.69), 0.0, 0.0, 1e-6);
    close(pr.forward(35.70, 139.75), 5428.064547, 2219.836163, 1e-4);
    close(pr.forward(35.60, 139.50), -17210.316027, -8856.025460, 1e-4);
    let yaml = "projector_type: TransverseMercator\nvertical_datum: WGS84\nmap_origin:\n  \
                latitude: 35.68\n  longitude: 139.69\n  altitude: 0.0\n";
    assert_eq!(parse_projector_info(yaml).unwrap(), s);
    let scaled = parse_projector_info(&format!("{yaml}scale_factor: 1.0\n")).unwrap();
    assert!(matches!(scaled, ProjectionSetting::Tmerc { k0, .. } if k0 == 1.0));
}

#[test]
fn mgrs_positions_are_the_metres_inside_the_grid_square() {
    // The mgrs package: (35.6762, 139.6503) is 54SUE 77855 48874, (35.70, 139.75) 54SUE 86912
    // 51394 (whole metres, truncated); PROJ's UTM 54N gives (377855.7760, 3948874.3922) and
    // (386912.4414, 3951394.8208), the square's corner being (300 km, 3900 km).
    let s: ProjectionSetting = "mgrs:54SUE".parse().unwrap();
    let pr = Projector::new(&projection_of(&s));
    close(pr.forward(35.6762, 139.6503), 77855.7760, 48874.3922, 0.002);
    close(pr.forward(35.70, 139.75), 86912.4414, 51394.8208, 0.002);
    // Southern hemisphere (56HLH, Sydney: 34435 50816) and an odd-numbered set (32UPU, Munich:
    // 91567 34734).
    let pr = Projector::new(&projection_of(&"mgrs:56HLH".parse().unwrap()));
    let p = pr.forward(-33.87, 151.21);
    assert!(p.x - 34435.0 < 1.0 && p.x >= 34435.0 && p.y - 50816.0 < 1.0 && p.y >= 50816.0);
    close(p, 34435.7061, 50816.3978, 0.002);
    let pr = Projector::new(&projection_of(&"mgrs:32UPU".parse().unwrap()));
    let p = pr.forward(48.137, 11.575);
    assert!(
        (p.x - 91567.5).abs() < 0.5 && (p.y - 34734.5).abs() < 0.5,
        "{p:?}"
    );
    let yaml = "projector_type: MGRS # Autoware's\nvertical_datum: WGS84\nmgrs_grid: 54SUE\n";
    assert_eq!(parse_projector_info(yaml).unwrap(), s);
    for bad in [
        "mgrs:54SIE",
        "mgrs:61SUE",
        "mgrs:54SU",
        "mgrs:SUE",
        "mgrs:54SAE",
    ] {
        assert!(bad.parse::<ProjectionSetting>().is_err(), "{bad}");
    }
}

#[test]
fn projector_info_names_every_autoware_type() {
    assert_eq!(
        parse_projector_info("projector_type: Local\n").unwrap(),
        ProjectionSetting::Local
    );
    assert_eq!(
        parse_projector_info(
            "projector_type: LocalCartesianUTM\nmap_origin:\n  latitude: 48.137\n  \
             longitude: 11.575\n"
        )
        .unwrap(),
        ProjectionSetting::Utm(Some((48.137, 11.575)))
    );
    for (bad, word) in [
        ("projector_type: LocalCartesian\n", "not supported"),
        ("projector_type: MGRS\n", "mgrs_grid"),
        ("projector_type: TransverseMercator\n", "map_origin"),
        ("vertical_datum: WGS84\n", "projector_type"),
        ("projector_type MGRS\n", "key: value"),
    ] {
        let e = parse_projector_info(bad).unwrap_err();
        assert!(e.contains(word) && !e.contains('\n'), "{bad}: {e}");
    }
}

#[test]
fn settings_print_and_parse_back() {
    for text in [
        "auto",
        "utm",
        "utm:48.1371234567,-11.5750000001",
        "+proj=tmerc +lat_0=48.137 +lon_0=11.575 +k=0.9996 +x_0=0 +y_0=0 +ellps=WGS84",
        "mgrs:54SUE",
        "local",
    ] {
        let s: ProjectionSetting = text.parse().unwrap();
        assert_eq!(s.to_string(), text);
        assert_eq!(s.to_string().parse::<ProjectionSetting>().unwrap(), s);
    }
    assert_eq!(
        "utm:48.137, 11.575".parse::<ProjectionSetting>().unwrap(),
        ProjectionSetting::Utm(Some((48.137, 11.575)))
    );
    for bad in [
        "",
        "utm:north",
        "tmerc",
        "mercator",
        "local:1,2",
        "utm:91,0",
    ] {
        let e = bad.parse::<ProjectionSetting>().unwrap_err();
        assert!(!e.contains('\n'), "{e}");
    }
}

#[test]
fn inverse_round_trips_in_every_projection() {
    let projections = [
        Projection::Utm { origin: (0.0, 0.0) },
        Projection::Utm {
            origin: (-33.87, 151.21),
        },
        projection_of(&"tmerc:35.68,139.69".parse().unwrap()),
        projection_of(&"mgrs:54SUE".parse().unwrap()),
        projection_of(&"mgrs:56HLH".parse().unwrap()),
    ];
    for p in &projections {
        let pr = Projector::new(p);
        let (lat0, lon0) = pr.inverse(DVec2::new(500.0, 500.0));
        for (dlat, dlon) in [(0.0, 0.0), (0.001, 0.002), (-0.004, 0.003), (0.01, -0.01)] {
            let q = pr.forward(lat0 + dlat, lon0 + dlon);
            let (lat, lon) = pr.inverse(q);
            assert!(
                (lat - lat0 - dlat).abs() < 1e-9 && (lon - lon0 - dlon).abs() < 1e-9,
                "{p}: {lat},{lon}"
            );
        }
    }
}

#[test]
fn other_zones_and_the_equator_round_trip_continuously() {
    // Sydney (zone 56, south), Munich (32), and points just south of the equator.
    for (lat0, lon0) in [(-33.87, 151.21), (48.137, 11.575), (0.0, 0.0)] {
        let pr = Projector::with_origin(lat0, lon0);
        for (dlat, dlon) in [(0.0, 0.0), (0.001, 0.002), (-0.004, 0.003), (0.01, -0.01)] {
            let p = pr.forward(lat0 + dlat, lon0 + dlon);
            assert!(p.length() < 2_000.0, "{lat0},{lon0}: {p:?}");
            let (lat, lon) = pr.inverse(p);
            assert!((lat - lat0 - dlat).abs() < 1e-9 && (lon - lon0 - dlon).abs() < 1e-9);
        }
    }
}
