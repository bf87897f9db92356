//! The IEEE 123-node feeder: bus names and default PCCs.

use super::*;

// ------------------------------------------------------------------------------------------
// IEEE 123-node feeder: bus names and default PCCs
// ------------------------------------------------------------------------------------------

/// MATPOWER bus number → IEEE 123-node name for `case_ieee123.m` (`data/ieee123/README.md`
/// §3: every branch length and every lumped load checks).
#[rustfmt::skip]
pub(super) const IEEE123_MP_TO_IEEE: [(u32, &str); 56] = [
    (1, "1"), (2, "7"), (3, "8"), (4, "13"), (5, "52"), (6, "53"), (7, "54"), (8, "55"),
    (9, "56"), (10, "57"), (11, "60"), (12, "62"), (13, "63"), (14, "64"), (15, "65"), (16, "66"),
    (17, "67"), (18, "72"), (19, "76"), (20, "77"), (21, "78"), (22, "79"), (23, "80"), (24, "81"),
    (25, "82"), (26, "83"), (27, "86"), (28, "87"), (29, "89"), (30, "91"), (31, "93"), (32, "95"),
    (33, "97"), (34, "98"), (35, "99"), (36, "100"), (37, "101"), (38, "105"), (39, "108"), (40, "18"),
    (41, "21"), (42, "23"), (43, "25"), (44, "28"), (45, "29"), (46, "30"), (47, "35"), (48, "40"),
    (49, "42"), (50, "44"), (51, "47"), (52, "48"), (53, "49"), (54, "50"), (55, "51"), (56, "150"),
];

/// IEEE terminals that the case merges into a neighbouring bus (README §3): 149 with 150
/// (ideal regulator), and the switch terminals 135, 152, 160, 197 with 35, 52, 67, 101.
pub(super) const IEEE123_MERGED: [(&str, u32); 5] = [
    ("149", 56),
    ("135", 47),
    ("152", 5),
    ("160", 17),
    ("197", 37),
];

/// Default PCC buses of the five microgrids of the IEEE 123-node case, MG1..MG5, as MATPOWER
/// numbers: `[56, 47, 5, 17, 37]` = IEEE nodes 150, 35, 52, 67, 101, the zone side of the
/// switch feeding each zone (`data/ieee123/README.md` §2).
pub fn ieee123_default_pcc() -> [u32; 5] {
    [56, 47, 5, 17, 37]
}

/// MATPOWER bus number of an IEEE 123-node name in `case_ieee123.m`: the 56 buses of the
/// case, plus the merged terminals 149, 135, 152, 160, 197. `None` for any other name (nodes
/// on one- and two-phase laterals are not buses of the balanced case).
pub fn ieee_name_to_bus(name: &str) -> Option<u32> {
    let name = name.trim();
    IEEE123_MP_TO_IEEE
        .iter()
        .find(|(_, n)| *n == name)
        .map(|(mp, _)| *mp)
        .or_else(|| {
            IEEE123_MERGED
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, mp)| *mp)
        })
}

/// IEEE 123-node name of a MATPOWER bus of `case_ieee123.m` (the inverse of
/// [`ieee_name_to_bus`] on the 56 buses; merged terminals map to the bus they merge into).
pub fn bus_to_ieee_name(bus: u32) -> Option<&'static str> {
    IEEE123_MP_TO_IEEE
        .iter()
        .find(|(mp, _)| *mp == bus)
        .map(|(_, n)| *n)
}

/// Read a bus reference as given on a command line: a MATPOWER bus number (`56`) or an IEEE
/// 123-node name (`ieee:150`, for `case_ieee123.m` only). Whether the bus exists in a given
/// case is checked later by [`reduce_case`].
pub fn parse_bus_ref(s: &str) -> Result<u32, MatpowerError> {
    let s = s.trim();
    if let Some(name) = s.strip_prefix("ieee:") {
        return ieee_name_to_bus(name).ok_or_else(|| {
            MatpowerError::BadBusRef(format!(
                "'{s}': IEEE node {name} is not a bus of the balanced IEEE 123-node case"
            ))
        });
    }
    match s.parse::<u32>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(MatpowerError::BadBusRef(format!(
            "'{s}' is neither a MATPOWER bus number (e.g. 56) nor an IEEE name (e.g. ieee:150)"
        ))),
    }
}
