use super::*;

#[test]
fn the_low_altitude_figures_are_the_specifications_at_10_ft() {
    // h = 10 ft: k = 0.18523; L_u = 10 / k^1.2 ft; sigma_u = sigma_w / k^0.4.
    let w20 = Turbulence::Light.w20_mps();
    let (l_u, l_w, s_u, s_w) = dryden_figures(2.0, w20);
    let k: f64 = 0.177 + 0.00823;
    assert!((l_w - 3.048).abs() < 1e-12);
    assert!((l_u - 3.048 / k.powf(1.2)).abs() < 1e-12);
    assert!((s_w - 0.1 * 15.0 * KNOT_MPS).abs() < 1e-12);
    assert!((s_u / s_w - 1.0 / k.powf(0.4)).abs() < 1e-12);
    // Light: sigma_w 0.77 m/s, sigma_u 1.51 m/s, L_u 23.05 m.
    assert!((s_w - 0.772).abs() < 1e-3, "{s_w}");
    assert!((s_u - 1.515).abs() < 1e-3, "{s_u}");
    assert!((l_u - 23.05).abs() < 0.01, "{l_u}");
}

#[test]
fn a_bad_key_or_value_names_it() {
    for (s, key) in [
        ("mean=-1", "mean"),
        ("mean=fast", "mean"),
        ("dir=inf", "dir"),
        ("turbulence=stormy", "turbulence"),
        ("gust=3@10", "gust"),
        ("gust=3@10+0", "gust"),
        ("step=8", "step"),
        ("step=800@2", "step"),
        ("seed=-2", "seed"),
        ("speed=3", "speed"),
        ("mean", "mean"),
    ] {
        let e = WindSpec::parse(s).unwrap_err();
        assert!(e.contains(key), "{s}: {e}");
    }
    let w =
        WindSpec::parse("mean=5, dir=90,turbulence=moderate,gust=3@10+2,step=8@20,seed=4").unwrap();
    assert_eq!(w.mean_mps, 5.0);
    assert_eq!(w.turbulence, Turbulence::Moderate);
    assert_eq!(
        w.gust,
        Some(Gust {
            peak_mps: 3.0,
            at_s: 10.0,
            length_s: 2.0
        })
    );
    assert_eq!(WindSpec::parse(&w.describe()).unwrap(), w);
}

#[test]
fn the_gust_and_the_step_have_their_shapes() {
    let w = WindSpec::parse("mean=2,gust=4@10+2,step=8@20").unwrap();
    assert_eq!(w.gust_at(9.99), 0.0);
    assert_eq!(w.gust_at(10.0), 0.0);
    assert!((w.gust_at(11.0) - 4.0).abs() < 1e-12);
    assert!((w.gust_at(10.5) - 2.0).abs() < 1e-12);
    assert!(w.gust_at(12.0).abs() < 1e-12);
    assert_eq!(w.gust_at(12.01), 0.0);
    assert_eq!(w.mean_at(19.999), 2.0);
    assert_eq!(w.mean_at(20.0), 8.0);
    // Along the direction: 90 deg blows toward +y.
    let mut f = WindField::new(WindSpec::parse("mean=3,dir=90").unwrap(), 1);
    let v = f.at(0.0, 1e-3, &Vector3::new(0.0, 0.0, 2.0), &Vector3::zeros());
    assert!(
        v[0].abs() < 1e-12 && (v[1] - 3.0).abs() < 1e-12 && v[2] == 0.0,
        "{v:?}"
    );
}

/// Mean of `f` over `x`.
fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Averaged periodogram of `x` sampled every `h` s, in Hann-windowed segments of `seg`
/// samples (the window keeps the leakage of the low frequencies out of the steep 1/omega^2
/// flank): the one-sided power spectral density over angular frequency (m^2/s^2 per
/// rad/s) at the segment's bins `bins`, each averaged over the segments.
fn psd(x: &[f64], h: f64, seg: usize, bins: &[usize]) -> Vec<f64> {
    let segs = x.len() / seg;
    bins.iter()
        .map(|&k| {
            let w = core::f64::consts::TAU * k as f64 / seg as f64;
            let hann =
                |n: usize| 0.5 - 0.5 * (core::f64::consts::TAU * n as f64 / seg as f64).cos();
            let power: f64 = (0..seg).map(|n| hann(n) * hann(n)).sum();
            let twiddle: Vec<(f64, f64)> = (0..seg)
                .map(|n| {
                    (
                        hann(n) * (w * n as f64).cos(),
                        hann(n) * (w * n as f64).sin(),
                    )
                })
                .collect();
            let mut p = 0.0;
            for s in 0..segs {
                let chunk = &x[s * seg..(s + 1) * seg];
                let (mut re, mut im) = (0.0, 0.0);
                for (v, (c, sn)) in chunk.iter().zip(&twiddle) {
                    re += v * c;
                    im -= v * sn;
                }
                // |X|^2 h / (sum w^2 pi): one-sided density over omega.
                p += (re * re + im * im) * h / (power * core::f64::consts::PI);
            }
            p / segs as f64
        })
        .collect()
}

#[test]
fn the_dryden_filters_have_the_specifications_variance_and_spectrum() {
    // Moderate turbulence at 2 m (10 ft), 5 m/s: tau_u = L_u / V = 4.4 s, tau_w = 0.61 s.
    // 40 000 s at 100 Hz: the sample variance of a process with correlation time tau is
    // within about sqrt(2 tau / T) (1.5 % for u) of the truth, 3 of those is 4.5 %;
    // tolerance 6 %.
    let h = 0.01;
    let n = 4_000_000;
    let spec = WindSpec::parse("turbulence=moderate,seed=7").unwrap();
    let mut f = WindField::new(spec, 0);
    let mut s = [
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    ];
    for _ in 0..n {
        let c = f.turbulence_step(h, 2.0, 5.0);
        for i in 0..3 {
            s[i].push(c[i]);
        }
    }
    let (l_u, l_w, s_u, s_w) = dryden_figures(2.0, Turbulence::Moderate.w20_mps());
    for (i, sigma) in [s_u, s_u, s_w].into_iter().enumerate() {
        let m = mean(&s[i]);
        let var = s[i].iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n as f64;
        assert!(
            (var / (sigma * sigma) - 1.0).abs() < 0.06,
            "component {i}: variance {var} against {}",
            sigma * sigma
        );
    }
    // The spectrum against MIL-F-8785C's, Phi(omega) over omega >= 0:
    // Phi_u = sigma^2 (2 L / (pi V)) / (1 + (L omega / V)^2),
    // Phi_v,w = sigma^2 (L / (pi V)) (1 + 3 (L omega / V)^2) / (1 + (L omega / V)^2)^2.
    // Segments of 4096 samples (40.96 s, bins of 0.153 rad/s), 976 of them: each averaged
    // bin has a relative spread of 1 / sqrt(976) = 3.2 %; three neighbouring bins average
    // to 1.9 %, 5 sigma of it and the periodogram's leakage at the lowest bin, 12 %.
    let seg = 4096;
    let v = 5.0;
    for (i, (sigma, l)) in [(s_u, l_u), (s_u, l_u), (s_w, l_w)].into_iter().enumerate() {
        for centre in [3usize, 10, 40] {
            let bins = [centre - 1, centre, centre + 1];
            let got = mean(&psd(&s[i], h, seg, &bins));
            let want = mean(
                &bins
                    .iter()
                    .map(|&k| {
                        let om = core::f64::consts::TAU * k as f64 / (seg as f64 * h);
                        let x = l * om / v;
                        if i == 0 {
                            sigma * sigma * 2.0 * l / (core::f64::consts::PI * v) / (1.0 + x * x)
                        } else {
                            sigma * sigma * l / (core::f64::consts::PI * v) * (1.0 + 3.0 * x * x)
                                / (1.0 + x * x).powi(2)
                        }
                    })
                    .collect::<Vec<_>>(),
            );
            assert!(
                (got / want - 1.0).abs() < 0.12,
                "component {i} at bin {centre}: {got} against {want}"
            );
        }
    }
}

#[test]
fn the_turbulence_keeps_its_strength_when_the_airspeed_changes() {
    // The airspeed jumps between 1 and 12 m/s every tick: every step keeps the state's
    // stationary distribution whatever its time constant, so the variance stays sigma^2.
    // 1 000 000 ticks of 10 ms with correlation times of 0.25 to 23 s: the variance of u is
    // within about 4 % (two standard deviations) of the truth, 8 % is the tolerance.
    let spec = WindSpec::parse("turbulence=light,seed=3").unwrap();
    let mut f = WindField::new(spec, 0);
    let n = 1_000_000;
    let mut sq = [0.0; 3];
    for k in 0..n {
        let c = f.turbulence_step(0.01, 2.0, if k % 2 == 0 { 1.0 } else { 12.0 });
        for i in 0..3 {
            sq[i] += c[i] * c[i];
        }
    }
    let (_, _, s_u, s_w) = dryden_figures(2.0, Turbulence::Light.w20_mps());
    for (i, sigma) in [s_u, s_u, s_w].into_iter().enumerate() {
        let var = sq[i] / n as f64;
        assert!(
            (var / (sigma * sigma) - 1.0).abs() < 0.08,
            "component {i}: {var}"
        );
    }
}

#[test]
fn the_same_seed_gives_the_same_wind() {
    let spec = WindSpec::parse("mean=5,turbulence=severe").unwrap();
    let run = |seed| {
        let mut f = WindField::new(spec, seed);
        (0..1000)
            .map(|k| {
                f.at(
                    k as f64 * 1e-3,
                    1e-3,
                    &Vector3::new(0.0, 0.0, 2.0),
                    &Vector3::zeros(),
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
}
