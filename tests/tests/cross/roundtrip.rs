//! The manifest survives postcard (what the edge reads) and JSON (what people
//! read) unchanged; the wire types keep the layout other languages rely on.

use dpx_shared::wire::{DecisionRequest, DecisionResponse, Status};
use dpx_shared::Manifest;
use dpx_tests::random_bundle;

#[test]
fn manifest_round_trips_through_postcard_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let (_, _, m) = random_bundle(dir.path(), &[32, 32], 1).unwrap();
    let bytes = postcard::to_allocvec(&m).unwrap();
    assert_eq!(Manifest::from_postcard(&bytes).unwrap(), m);
    let mut buf = [0u8; 4096];
    let used = m.to_postcard(&mut buf).unwrap().len();
    assert_eq!(&buf[..used], &bytes[..]);
    let json = serde_json::to_string(&m).unwrap();
    assert!(
        json.contains(&m.files[0].sha256.to_string()),
        "checksums are hex in JSON"
    );
    assert_eq!(serde_json::from_str::<Manifest>(&json).unwrap(), m);
    // What is on disk is what was returned.
    assert_eq!(
        Manifest::from_postcard(&std::fs::read(dir.path().join("manifest.bin")).unwrap()).unwrap(),
        m
    );
}

/// One struct's layout as `docs/wire.md` gives it: size, alignment, and per
/// field (in order) its name, offset and size.
struct DocLayout {
    size: usize,
    align: usize,
    fields: Vec<(String, usize, usize)>,
}

/// The layout of the struct `name` from the doc's heading ("## `NAME` (S
/// bytes, alignment A, ...)") and the table under it.
fn doc_layout(doc: &str, name: &str) -> DocLayout {
    let heading = format!("## `{name}` (");
    let at = doc
        .find(&heading)
        .unwrap_or_else(|| panic!("docs/wire.md has no {heading}"));
    let section = &doc[at + heading.len()..];
    let number =
        |s: &str| -> usize { s.trim().parse().unwrap_or_else(|_| panic!("{name}: {s:?}")) };
    let head = section.lines().next().unwrap();
    let size = number(head.split(" bytes").next().unwrap());
    let align = number(
        head.split("alignment ")
            .nth(1)
            .unwrap()
            .split(',')
            .next()
            .unwrap(),
    );
    let fields = section
        .lines()
        .skip_while(|l| !l.starts_with("| 0 |"))
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (
                cells[4].trim_matches('`').to_string(),
                number(cells[1]),
                number(cells[2]),
            )
        })
        .collect();
    DocLayout {
        size,
        align,
        fields,
    }
}

/// The wire types' layout is the one `docs/wire.md` documents for clients
/// in other languages, read from the doc itself: a change to either side
/// without the other fails here.
#[test]
fn wire_layout_is_the_documented_one() {
    use std::mem::{align_of, offset_of, size_of};
    fn size_at<T>(_: *const T) -> usize {
        size_of::<T>()
    }
    macro_rules! fields {
        ($t:ty: $($f:ident),*) => {{
            let v = std::mem::MaybeUninit::<$t>::uninit();
            let p = v.as_ptr();
            vec![$((
                stringify!($f).to_string(),
                offset_of!($t, $f),
                // SAFETY: only the field's address is taken, never read.
                size_at(unsafe { std::ptr::addr_of!((*p).$f) }),
            )),*]
        }};
    }
    let doc =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/wire.md")).unwrap();
    let request = doc_layout(&doc, "DpxDecisionRequest");
    assert_eq!(
        (request.size, request.align),
        (size_of::<DecisionRequest>(), align_of::<DecisionRequest>())
    );
    assert_eq!(
        request.fields,
        fields!(DecisionRequest: version, obs_len, goal_len, n, select, flags, seq, noise_key, deadline_ns, obs, goal)
    );
    let response = doc_layout(&doc, "DpxDecisionResponse");
    assert_eq!(
        (response.size, response.align),
        (
            size_of::<DecisionResponse>(),
            align_of::<DecisionResponse>()
        )
    );
    assert_eq!(
        response.fields,
        fields!(DecisionResponse: version, status, seq, action_len, chosen, n, score, compute_ns, action)
    );
    // The doc's status table, code by code.
    let statuses: Vec<(u32, String)> = doc[doc.find("## Status codes").unwrap()..]
        .lines()
        .filter(|l| l.starts_with("| ") && l.chars().nth(2).is_some_and(|c| c.is_ascii_digit()))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (
                cells[1].parse().unwrap(),
                cells[2].trim_matches('`').to_string(),
            )
        })
        .collect();
    assert_eq!(statuses.len(), 10, "{statuses:?}");
    for (code, name) in statuses {
        assert_eq!(format!("{:?}", Status::from_u32(code)), name, "code {code}");
    }
    assert!(doc.contains(&format!(
        "wire version, **{}**",
        dpx_shared::wire::WIRE_VERSION
    )));
}
