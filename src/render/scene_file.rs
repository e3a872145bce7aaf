//! The scene file's tables (`scenes/*.toml`): which generator builds the family and the
//! ranges it draws from. Every table has defaults; a file names what it changes.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::shade::RenderParams;
use super::viewpoint::CameraParams;

type R2 = [f32; 2];

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Generator {
    Room,
    Corridor,
    Street,
    Meshes,
}

/// A scene file. Every table has defaults; a file names its generator and what it changes.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    pub generator: Generator,
    #[serde(default)]
    pub room: RoomParams,
    #[serde(default)]
    pub corridor: CorridorParams,
    #[serde(default)]
    pub street: StreetParams,
    #[serde(default)]
    pub meshes: MeshesParams,
    #[serde(default)]
    pub camera: CameraParams,
    #[serde(default)]
    pub render: RenderParams,
}

/// Furnished rooms: walls with doors and windows as openings, furniture, and a distant
/// enclosure seen through the openings.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoomParams {
    pub width_m: R2,
    pub depth_m: R2,
    pub height_m: R2,
    pub doors: [usize; 2],
    pub windows: [usize; 2],
    /// Pieces of furniture (fewer when the room is full, with `families`).
    pub furniture: [usize; 2],
    /// `boxes`: cabinets, four-legged tables, shelves, pillars and barrels anywhere on the
    /// floor (the default). `families`: chairs, tables and dining sets, sofas, beds, desks
    /// with monitors, shelves holding books, wardrobes, lamps and plants, each made of
    /// several parts, against walls or free-standing without overlaps, with small objects
    /// on their surfaces.
    pub style: FurnitureStyle,
    /// Small objects (cups, bowls, bottles, books, boxes, balls) per table or desk top.
    pub objects_per_surface: [usize; 2],
    /// Chance that a solid block fills one corner of the room (an L-shaped room).
    pub l_shape_chance: f32,
    /// Chance of a second furnished room behind a door in the first room's back wall.
    pub second_room_chance: f32,
    /// The second room's depth (metres).
    pub second_room_depth_m: R2,
    /// The user's OBJ/PLY meshes scattered on the floor as clutter (keys as in
    /// `[[meshes.items]]`; paths relative to the scene file).
    pub assets: Vec<MeshItem>,
    /// Chance that a door opening holds its leaf, standing open 10-95 degrees into the
    /// room. Above 0, the floor each door sweeps is also kept free of furniture.
    pub door_leaf_chance: f32,
    /// Frames, mullions and sills in the windows, and either curtains either side or now
    /// and then a radiator below.
    pub window_fittings: bool,
    /// Things hung on the walls: shelves holding books or objects, cabinets, TVs, pictures.
    pub wall_items: [usize; 2],
    /// Lamps hanging from the ceiling on cords.
    pub pendants: [usize; 2],
    /// Boxes, bins, bags, shoes, stools and poufs on the free floor (`families` only).
    pub floor_clutter: [usize; 2],
    /// The pieces of furniture are look targets: with `camera.aim_chance`, views aim at
    /// one, as people photograph things rather than walls (`families` only).
    pub look_at_furniture: bool,
    /// Chance that a piece of furniture, a wall shelf or cabinet or a piece of clutter is
    /// near-black (albedo 1.5-5 %), which structured-light sensors partly miss
    /// (`families` only).
    pub dark_chance: f32,
}

impl Default for RoomParams {
    fn default() -> Self {
        Self {
            width_m: [3.0, 8.0],
            depth_m: [3.0, 9.0],
            height_m: [2.4, 3.4],
            doors: [0, 2],
            windows: [0, 3],
            furniture: [3, 10],
            style: FurnitureStyle::Boxes,
            objects_per_surface: [0, 4],
            l_shape_chance: 0.0,
            second_room_chance: 0.0,
            second_room_depth_m: [2.5, 5.0],
            assets: Vec::new(),
            door_leaf_chance: 0.0,
            window_fittings: false,
            wall_items: [0, 0],
            pendants: [0, 0],
            floor_clutter: [0, 0],
            look_at_furniture: false,
            dark_chance: 0.0,
        }
    }
}

impl RoomParams {
    pub(crate) fn validate(&self) -> Result<(), String> {
        let chances = [
            ("l_shape_chance", self.l_shape_chance),
            ("second_room_chance", self.second_room_chance),
            ("door_leaf_chance", self.door_leaf_chance),
            ("dark_chance", self.dark_chance),
        ];
        match chances.into_iter().find(|(_, c)| !(0.0..=1.0).contains(c)) {
            Some((name, c)) => Err(format!("room.{name} {c} is not a probability")),
            None => Ok(()),
        }
    }
}

/// How a room is furnished (see [`RoomParams::style`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FurnitureStyle {
    Boxes,
    Families,
}

/// Corridors with stair-like steps and recesses.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CorridorParams {
    pub width_m: R2,
    pub length_m: R2,
    pub height_m: R2,
    pub steps: [usize; 2],
    pub step_rise_m: R2,
    pub step_run_m: R2,
    pub clutter: [usize; 2],
}

impl Default for CorridorParams {
    fn default() -> Self {
        Self {
            width_m: [1.5, 3.0],
            length_m: [10.0, 30.0],
            height_m: [2.4, 3.2],
            steps: [0, 12],
            step_rise_m: [0.14, 0.2],
            step_run_m: [0.25, 0.35],
            clutter: [0, 6],
        }
    }
}

/// How a street scene's buildings stand.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StreetLayout {
    /// Two rows of buildings along a road.
    Street,
    /// Buildings around a square.
    Plaza,
}

/// Outdoor streets or plazas: ground, buildings, poles, cars as box assemblies; the sky is
/// a miss (written as the far value).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreetParams {
    pub layout: StreetLayout,
    pub road_width_m: R2,
    pub building_height_m: R2,
    pub buildings_per_side: [usize; 2],
    pub cars: [usize; 2],
    pub poles: [usize; 2],
}

impl Default for StreetParams {
    fn default() -> Self {
        Self {
            layout: StreetLayout::Street,
            road_width_m: [8.0, 20.0],
            building_height_m: [6.0, 40.0],
            buildings_per_side: [3, 8],
            cars: [0, 8],
            poles: [2, 12],
        }
    }
}

/// Triangle meshes (OBJ or PLY) placed with transforms in a box room or on open ground.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeshesParams {
    /// "room" (the room generator's room, without furniture) or "ground".
    pub base: String,
    pub items: Vec<MeshItem>,
}

impl Default for MeshesParams {
    fn default() -> Self {
        Self { base: "room".into(), items: Vec::new() }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshItem {
    /// OBJ or PLY file, relative to the scene file.
    pub path: PathBuf,
    #[serde(default = "one_one")]
    pub count: [usize; 2],
    /// Uniform scale range (the mesh's own units times this = metres).
    #[serde(default = "unit_scale")]
    pub scale: R2,
    #[serde(default = "full_turn")]
    pub yaw_deg: R2,
    /// Lift above the floor (metres); meshes rest on y = 0 at lift 0.
    #[serde(default)]
    pub lift_m: R2,
}

fn one_one() -> [usize; 2] {
    [1, 1]
}
fn unit_scale() -> R2 {
    [1.0, 1.0]
}
fn full_turn() -> R2 {
    [0.0, 360.0]
}
