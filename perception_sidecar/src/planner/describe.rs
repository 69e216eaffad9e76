//! A visual-target description from the target's colour and size, in the words the paper's
//! decomposition prompt asks of Gemini: one word for the colour, with "light" or "dark" where
//! it helps.

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};

/// The colour's name: a hue word (red, orange, yellow, green, cyan, blue, purple, pink,
/// brown) or a grey level (white, grey, black), with "light"/"dark" for the brightness.
pub fn colour_name(rgb: [u8; 3]) -> String {
    let [r, g, b] = rgb.map(|x| f64::from(x) / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let chroma = max - min;
    let saturation = if max > 0.0 { chroma / max } else { 0.0 };
    if saturation < 0.15 {
        return match max {
            m if m > 0.85 => "white",
            m if m > 0.65 => "light grey",
            m if m > 0.35 => "grey",
            m if m > 0.15 => "dark grey",
            _ => "black",
        }
        .into();
    }
    let hue = 60.0
        * if max == r {
            ((g - b) / chroma).rem_euclid(6.0)
        } else if max == g {
            (b - r) / chroma + 2.0
        } else {
            (r - g) / chroma + 4.0
        };
    let word = match hue {
        h if !(15.0..345.0).contains(&h) => "red",
        h if h < 40.0 => {
            if max < 0.6 {
                "brown"
            } else {
                "orange"
            }
        }
        h if h < 70.0 => {
            if max < 0.5 {
                "brown"
            } else {
                "yellow"
            }
        }
        h if h < 165.0 => "green",
        h if h < 195.0 => "cyan",
        h if h < 260.0 => "blue",
        h if h < 300.0 => "purple",
        _ => "pink",
    };
    let shade = if max < 0.35 {
        "dark "
    } else if saturation < 0.35 && max > 0.8 && word != "brown" {
        "light "
    } else {
        ""
    };
    format!("{shade}{word}")
}

/// The extents of `points` along their principal axes, largest first (m): the spread between
/// the 5th and 95th percentiles, so a stray pixel does not inflate it.
pub fn extents(points: &[Point3<f64>]) -> [f64; 3] {
    if points.len() < 3 {
        return [0.0; 3];
    }
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let cov = points.iter().fold(Matrix3::zeros(), |a, p| {
        let d = p.coords - mean;
        a + d * d.transpose()
    }) / n;
    let axes = SymmetricEigen::new(cov).eigenvectors;
    let mut e: Vec<f64> = (0..3)
        .map(|k| {
            let axis = axes.column(k);
            let mut along: Vec<f64> = points
                .iter()
                .map(|p| axis.dot(&(p.coords - mean)))
                .collect();
            along.sort_by(f64::total_cmp);
            let at = |q: f64| along[((along.len() - 1) as f64 * q).round() as usize];
            at(0.95) - at(0.05)
        })
        .collect();
    e.sort_by(|a, b| b.total_cmp(a));
    [e[0], e[1], e[2]]
}

/// The most common colour name among `colours` (a red strawberry with a green leaf is red;
/// its mean colour would be brown).
pub fn dominant_colour_name(colours: impl Iterator<Item = [u8; 3]>) -> String {
    let mut counts: std::collections::HashMap<String, usize> = std::collections::HashMap::new();
    for c in colours {
        *counts.entry(colour_name(c)).or_default() += 1;
    }
    counts
        .into_iter()
        .max_by(|a, b| a.1.cmp(&b.1).then_with(|| b.0.cmp(&a.0)))
        .map_or_else(|| "unseen".into(), |(name, _)| name)
}

/// "the red object, about 5 × 4 cm": the description the plan and a person read.
pub fn describe(colour: &str, extents_m: [f64; 3]) -> String {
    let cm = |m: f64| (m * 100.0).round().max(1.0);
    format!(
        "the {colour} object, about {} × {} cm",
        cm(extents_m[0]),
        cm(extents_m[1])
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_get_one_word_and_a_shade() {
        assert_eq!(colour_name([200, 40, 40]), "red");
        assert_eq!(colour_name([40, 170, 60]), "green");
        assert_eq!(colour_name([40, 60, 200]), "blue");
        assert_eq!(colour_name([230, 200, 40]), "yellow");
        assert_eq!(colour_name([120, 70, 40]), "brown");
        assert_eq!(colour_name([235, 235, 240]), "white");
        assert_eq!(colour_name([45, 45, 50]), "dark grey");
        assert_eq!(colour_name([20, 20, 22]), "black");
        assert_eq!(colour_name([20, 30, 70]), "dark blue");
    }

    #[test]
    fn extents_ignore_stray_points() {
        let mut points: Vec<Point3<f64>> = (0..100)
            .flat_map(|i| {
                (0..50).map(move |j| Point3::new(i as f64 * 0.001, j as f64 * 0.001, 0.3))
            })
            .collect();
        points.push(Point3::new(1.0, 1.0, 0.3));
        let e = extents(&points);
        assert!(
            (e[0] - 0.09).abs() < 0.01 && (e[1] - 0.045).abs() < 0.01,
            "{e:?}"
        );
        assert_eq!(describe("red", e), "the red object, about 9 × 5 cm");
        let strawberry =
            std::iter::repeat_n([200, 30, 40], 90).chain(std::iter::repeat_n([40, 140, 40], 10));
        assert_eq!(dominant_colour_name(strawberry), "red");
    }
}
