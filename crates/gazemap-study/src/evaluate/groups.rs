//! The marker groups of Table I ([`Group`]), resolved once per markers file
//! ([`TableGroups`]), and the nominal levels of the reliability diagram.

use std::collections::BTreeMap;

use gazemap_formats::{MarkerSet, TableGroup};
use serde::Serialize;

/// The marker groups of Table I (ids of the paper's Fig. 1(b)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Every marker.
    All,
    /// Windshield near the frontal gaze: 1, 2, 5, 6, 10, 11.
    LeftWindshield,
    /// Windshield to the driver's right: 3, 4, 7, 8, 9, 12, 13.
    RightWindshield,
    /// Mirrors, side windows, speedometer, radio, gear: 14–21.
    OutsideWindshield,
}

impl Group {
    /// The groups, in Table I's order.
    pub const ALL: [Group; 4] = [
        Group::All,
        Group::LeftWindshield,
        Group::RightWindshield,
        Group::OutsideWindshield,
    ];

    /// The key in table1.json.
    pub fn as_str(self) -> &'static str {
        match self {
            Group::All => "all",
            Group::LeftWindshield => "left_windshield",
            Group::RightWindshield => "right_windshield",
            Group::OutsideWindshield => "outside_windshield",
        }
    }

    /// Table I's column title.
    pub fn title(self) -> &'static str {
        match self {
            Group::All => "All Markers",
            Group::LeftWindshield => "Left Windshield",
            Group::RightWindshield => "Right Windshield",
            Group::OutsideWindshield => "Outside Windshield",
        }
    }

    /// The group of a file's [`TableGroup`].
    pub fn from_table_group(g: TableGroup) -> Self {
        match g {
            TableGroup::LeftWindshield => Group::LeftWindshield,
            TableGroup::RightWindshield => Group::RightWindshield,
            TableGroup::OutsideWindshield => Group::OutsideWindshield,
        }
    }

    /// Whether a marker id of the **paper's numbering** belongs to the group (ids outside 1–21
    /// are only in `All`). The evaluation resolves groups from the markers file instead
    /// ([`TableGroups`]); this is its default for a paper-numbered car.
    pub fn contains(self, marker: u32) -> bool {
        match self {
            Group::All => true,
            Group::LeftWindshield => matches!(marker, 1 | 2 | 5 | 6 | 10 | 11),
            Group::RightWindshield => matches!(marker, 3 | 4 | 7 | 8 | 9 | 12 | 13),
            Group::OutsideWindshield => (14..=21).contains(&marker),
        }
    }
}

/// How the groups of a markers file were resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GroupSource {
    /// Every marker declares its `table_group`.
    File,
    /// No marker declares one and the car is numbered as the paper's (ids 1–21 with the
    /// paper's kinds: 1–13 windshield, 14–16 mirrors, 17–18 side windows, 19 speedometer,
    /// 20 radio, 21 gear): the paper's ids.
    PaperIds,
    /// Some or none declare one and the car is not the paper's: declared groups where given;
    /// otherwise mirrors, side windows, speedometer, radio and gear are outside the
    /// windshield, and windshield or other markers without a key are in no group but `All`.
    Rule,
}

/// Each marker's group in Table I, resolved once from the markers file: a marker's own
/// `table_group` key when it has one; otherwise the paper's ids for a paper-numbered car
/// ([`GroupSource::PaperIds`]) or the rule of [`GroupSource::Rule`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableGroups {
    /// Marker id → its group (`None`: only in `All`).
    pub of: BTreeMap<u32, Option<Group>>,
    /// How the groups were resolved.
    pub source: GroupSource,
}

impl TableGroups {
    /// Resolves the groups of a car's markers.
    pub fn from_markers(markers: &MarkerSet) -> Self {
        use gazemap_formats::MarkerGroup as K;
        let declared = markers.iter().filter(|m| m.table_group.is_some()).count();
        let paper_kind = |id: u32| match id {
            1..=13 => Some(K::Windshield),
            14..=16 => Some(K::Mirror),
            17 | 18 => Some(K::SideWindow),
            19 => Some(K::Speedometer),
            20 => Some(K::Radio),
            21 => Some(K::Gear),
            _ => None,
        };
        let paper_numbered =
            markers.len() == 21 && markers.iter().all(|m| paper_kind(m.id) == Some(m.group));
        let source = if declared == markers.len() {
            GroupSource::File
        } else if paper_numbered {
            GroupSource::PaperIds
        } else {
            GroupSource::Rule
        };
        let of = markers
            .iter()
            .map(|m| {
                let g = match (m.table_group, source) {
                    (Some(g), _) => Some(Group::from_table_group(g)),
                    (None, GroupSource::PaperIds) => [
                        Group::LeftWindshield,
                        Group::RightWindshield,
                        Group::OutsideWindshield,
                    ]
                    .into_iter()
                    .find(|g| g.contains(m.id)),
                    (None, _) => match m.group {
                        K::Windshield | K::Other => None,
                        _ => Some(Group::OutsideWindshield),
                    },
                };
                (m.id, g)
            })
            .collect();
        Self { of, source }
    }

    /// The group of a marker (`None`: only in `All`, also for an unknown id).
    pub fn group(&self, marker: u32) -> Option<Group> {
        self.of.get(&marker).copied().flatten()
    }

    /// Whether a marker is in a group of the table (every marker is in `All`).
    pub fn contains(&self, group: Group, marker: u32) -> bool {
        group == Group::All || self.group(marker) == Some(group)
    }
}

/// The nominal levels of the reliability diagram: 5%, 10%, …, 95%.
pub const RELIABILITY_LEVELS: [f64; 19] = [
    0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50, 0.55, 0.60, 0.65, 0.70, 0.75, 0.80,
    0.85, 0.90, 0.95,
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_are_the_papers() {
        let left: Vec<u32> = (1..=21)
            .filter(|&m| Group::LeftWindshield.contains(m))
            .collect();
        let right: Vec<u32> = (1..=21)
            .filter(|&m| Group::RightWindshield.contains(m))
            .collect();
        let out: Vec<u32> = (1..=21)
            .filter(|&m| Group::OutsideWindshield.contains(m))
            .collect();
        assert_eq!(left, [1, 2, 5, 6, 10, 11]);
        assert_eq!(right, [3, 4, 7, 8, 9, 12, 13]);
        assert_eq!(out, (14..=21).collect::<Vec<_>>());
        assert!(!Group::OutsideWindshield.contains(22) && Group::All.contains(22));
    }
}
