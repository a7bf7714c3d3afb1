//! The formation's roles in the studio: each robot dances the main dance,
//! its mirror, or a dance of its own; saved with the show
//! ([`crate::choreo::show`]).

use std::path::{Path, PathBuf};

use crate::choreo::show::{mirrored, Role, Show};
use crate::choreo::{Choreography, Sampler};
use crate::render::Formation;

/// One robot's role and the sampler of what it dances.
#[derive(Debug, Clone)]
struct Slot {
    role: Role,
    /// Its own dance, when the role names one.
    own: Option<Choreography>,
    sampler: Sampler,
}

/// The roles of the formation, and who stands where.
#[derive(Debug, Clone, Default)]
pub struct Roles {
    slots: Vec<Slot>,
    /// The robots' names in formation order (a place, once taken, is that
    /// name's for the show: saved with it, kept when the robot leaves).
    places: Vec<String>,
    /// Where the places stand on the floor (the first ones; the others on
    /// the grid), as the show saves it.
    floor: Vec<[f32; 2]>,
    /// The place being dragged in the top view.
    dragging: Option<usize>,
    /// The path fields of the panel.
    own_path: String,
    show_path: String,
}

fn sampler_for(main: &Choreography, role: &Role, own: Option<&Choreography>) -> Sampler {
    let d = own.unwrap_or(main);
    if role.mirror {
        Sampler::new(&mirrored(d))
    } else {
        Sampler::new(d)
    }
}

impl Roles {
    /// The sampler robot `i` dances with, if its role is not the main dance as is.
    pub fn sampler(&self, i: usize) -> Option<&Sampler> {
        self.slots
            .get(i)
            .filter(|s| s.role.mirror || s.own.is_some())
            .map(|s| &s.sampler)
    }

    /// The role of robot `i`.
    pub fn role(&self, i: usize) -> Role {
        self.slots.get(i).map(|s| s.role.clone()).unwrap_or_default()
    }

    /// Sets the role of robot `i` (its own dance already loaded, if any).
    pub fn set(&mut self, main: &Choreography, i: usize, role: Role, own: Option<Choreography>) {
        while self.slots.len() <= i {
            self.slots.push(Slot {
                role: Role::default(),
                own: None,
                sampler: Sampler::new(main),
            });
        }
        let sampler = sampler_for(main, &role, own.as_ref());
        self.slots[i] = Slot { role, own, sampler };
    }

    /// The main dance changed: the roles that follow it follow.
    pub fn main_changed(&mut self, main: &Choreography) {
        for s in &mut self.slots {
            if s.own.is_none() && s.role.mirror {
                s.sampler = sampler_for(main, &s.role, None);
            }
        }
    }

    /// The place of the robot named `name`: its own if it has one, else the
    /// next after every place taken (nobody else moves).
    pub fn place_of(&mut self, name: &str) -> usize {
        if let Some(i) = self.places.iter().position(|n| n == name) {
            return i;
        }
        self.places.push(name.to_string());
        self.places.len() - 1
    }

    /// Where the places of a formation of `places` stand.
    pub fn formation(&self, places: usize) -> Formation {
        Formation {
            places,
            floor: self.floor.clone(),
        }
    }

    /// Place `i` stands at `at` (x, y on the floor, m); the places before
    /// it that had none keep where the grid of `places` put them.
    pub fn set_position(&mut self, i: usize, at: [f32; 2], places: usize) {
        let grid = self.formation(places.max(i + 1));
        while self.floor.len() <= i {
            let p = grid.position(self.floor.len());
            self.floor.push([p.x, p.y]);
        }
        let m = crate::choreo::show::MAX_FLOOR_M as f32;
        self.floor[i] = [at[0].clamp(-m, m), at[1].clamp(-m, m)];
    }

    /// The formation editor: the floor from above, the audience at the
    /// bottom, each place a dot in its colour with its robot's name; drag a
    /// dot to move the place (on a 5 cm grid). Returns a status line when a
    /// place was moved or the grid restored.
    pub fn formation_ui(&mut self, ui: &mut egui::Ui, places: usize) -> Option<String> {
        let formation = self.formation(places);
        let size = egui::vec2(ui.available_width().clamp(160.0, 420.0), 200.0);
        let (rect, response) = ui.allocate_exact_size(size, egui::Sense::click_and_drag());
        response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Canvas, true, "formation"));
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 2.0, egui::Color32::from_gray(24));
        // A drag this widget no longer sees (folded, another mode) is over.
        if self.dragging.is_some() && !response.dragged() && !response.drag_stopped() {
            self.dragging = None;
        }
        // A fixed scale while dragging, so the floor does not slide away
        // under the pointer; else the places with a metre around them.
        let (lo, hi) = formation.bounds();
        let half = ((hi.x - lo.x).max(hi.y - lo.y) / 2.0 + 1.0).max(2.0);
        let scale = if self.dragging.is_some() {
            ui.data(|d| d.get_temp::<f32>(response.id))
                .unwrap_or((rect.height() - 24.0).min(rect.width() - 8.0) / (2.0 * half))
        } else {
            (rect.height() - 24.0).min(rect.width() - 8.0) / (2.0 * half)
        };
        ui.data_mut(|d| d.insert_temp(response.id, scale));
        let centre = if self.dragging.is_some() {
            ui.data(|d| d.get_temp::<[f32; 2]>(response.id.with("centre")))
                .unwrap_or([(lo.x + hi.x) / 2.0, (lo.y + hi.y) / 2.0])
        } else {
            [(lo.x + hi.x) / 2.0, (lo.y + hi.y) / 2.0]
        };
        ui.data_mut(|d| d.insert_temp(response.id.with("centre"), centre));
        let mid = rect.center() - egui::vec2(0.0, 8.0);
        // Seen from above, the robots facing the audience (down): their
        // left (+y) is the screen's right.
        let to_screen = |x: f32, y: f32| egui::pos2(mid.x + (y - centre[1]) * scale, mid.y + (x - centre[0]) * scale);
        let to_floor = |p: egui::Pos2| [centre[0] + (p.y - mid.y) / scale, centre[1] + (p.x - mid.x) / scale];
        // A line a metre.
        let (f0, f1) = (to_floor(rect.left_top()), to_floor(rect.right_bottom()));
        for m in (f0[0].floor() as i32)..=(f1[0].ceil() as i32) {
            let y = to_screen(m as f32, 0.0).y;
            painter.line_segment(
                [egui::pos2(rect.left(), y), egui::pos2(rect.right(), y)],
                egui::Stroke::new(0.5, egui::Color32::from_gray(if m == 0 { 70 } else { 40 })),
            );
        }
        for m in (f0[1].floor() as i32)..=(f1[1].ceil() as i32) {
            let x = to_screen(0.0, m as f32).x;
            painter.line_segment(
                [egui::pos2(x, rect.top()), egui::pos2(x, rect.bottom())],
                egui::Stroke::new(0.5, egui::Color32::from_gray(if m == 0 { 70 } else { 40 })),
            );
        }
        painter.text(
            egui::pos2(rect.center().x, rect.bottom() - 2.0),
            egui::Align2::CENTER_BOTTOM,
            "audience (a line a metre)",
            egui::FontId::proportional(10.0),
            egui::Color32::from_gray(140),
        );
        let dots: Vec<egui::Pos2> = (0..places)
            .map(|i| {
                let p = formation.position(i);
                to_screen(p.x, p.y)
            })
            .collect();
        let mut status = None;
        if response.drag_started() {
            let origin = ui
                .input(|i| i.pointer.press_origin())
                .or(response.interact_pointer_pos());
            self.dragging = origin.and_then(|o| {
                dots.iter()
                    .enumerate()
                    .filter(|(_, d)| d.distance(o) <= 9.0)
                    .min_by(|a, b| a.1.distance(o).total_cmp(&b.1.distance(o)))
                    .map(|(i, _)| i)
            });
        }
        let held = self.dragging;
        let at = response.interact_pointer_pos().map(|p| {
            let f = to_floor(p);
            [(f[0] / 0.05).round() * 0.05, (f[1] / 0.05).round() * 0.05]
        });
        for (i, d) in dots.iter().enumerate() {
            let d = match (held, at) {
                (Some(h), Some(a)) if h == i => to_screen(a[0], a[1]),
                _ => *d,
            };
            painter.circle(
                d,
                6.0,
                place_colour(i, false),
                egui::Stroke::new(1.0, egui::Color32::from_gray(10)),
            );
            let name = self.places.get(i).cloned().unwrap_or_else(|| format!("{}", i + 1));
            painter.text(
                d + egui::vec2(8.0, -6.0),
                egui::Align2::LEFT_BOTTOM,
                name,
                egui::FontId::proportional(10.0),
                egui::Color32::from_gray(210),
            );
        }
        if response.drag_stopped() {
            if let (Some(i), Some(a)) = (self.dragging.take(), at) {
                self.set_position(i, a, places);
                let who = self
                    .places
                    .get(i)
                    .cloned()
                    .unwrap_or_else(|| format!("place {}", i + 1));
                status = Some(format!("{who} stands at x {:.2} m, y {:.2} m", a[0], a[1]));
            }
        }
        if !self.floor.is_empty()
            && ui
                .small_button("Back to the grid")
                .on_hover_text("Every place where the studio puts it")
                .clicked()
        {
            self.floor.clear();
            status = Some("every place on the grid".into());
        }
        status
    }

    /// The names in formation order.
    pub fn places(&self) -> &[String] {
        &self.places
    }

    /// The show file for these roles, with the main dance at `dance_path`.
    pub fn to_show(&self, show_path: &Path, dance_path: &Path) -> Show {
        Show {
            format: 1,
            dance: relative(show_path, dance_path),
            roles: self
                .slots
                .iter()
                .map(|s| Role {
                    dance: s.role.dance.as_ref().map(|f| relative(show_path, Path::new(f))),
                    mirror: s.role.mirror,
                })
                .collect(),
            places: self.places.clone(),
            floor: self.floor.iter().map(|[x, y]| (f64::from(*x), f64::from(*y))).collect(),
        }
    }

    /// Loads the roles of `show` (at `show_path`), the main dance given.
    pub fn from_show(show: &Show, show_path: &Path, main: &Choreography) -> Result<Self, String> {
        let mut roles = Self::default();
        for (i, r) in show.roles.iter().enumerate() {
            let own = match &r.dance {
                Some(f) => Some(crate::choreo::load(&Show::resolve(show_path, f)).map_err(|e| e.to_string())?),
                None => None,
            };
            roles.set(main, i, r.clone(), own);
        }
        roles.places = show.places.clone();
        roles.floor = show.floor.iter().map(|(x, y)| [*x as f32, *y as f32]).collect();
        Ok(roles)
    }

    /// The panel: a line per robot; returns a status line, and the show to
    /// open (its path) when asked.
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        main: &Choreography,
        main_path: Option<&Path>,
        robots: usize,
    ) -> (Option<String>, Option<PathBuf>) {
        let mut status = None;
        let mut open = None;
        for i in 0..robots.max(1) {
            let role = self.role(i);
            let current = match (&role.dance, role.mirror) {
                (None, false) => "main dance".to_string(),
                (None, true) => "main, mirrored".to_string(),
                (Some(f), false) => f.clone(),
                (Some(f), true) => format!("{f}, mirrored"),
            };
            let who = match self.places.get(i) {
                Some(name) => format!("{}: {name}", i + 1),
                None => format!("place {}", i + 1),
            };
            ui.horizontal(|ui| {
                swatch(ui, i, false);
                egui::ComboBox::new(("role", i), who.clone())
                    .selected_text(current)
                    .show_ui(ui, |ui| {
                        if ui
                            .selectable_label(role.dance.is_none() && !role.mirror, "main dance")
                            .clicked()
                        {
                            self.set(main, i, Role::default(), None);
                        }
                        if ui
                            .selectable_label(role.dance.is_none() && role.mirror, "main, mirrored")
                            .clicked()
                        {
                            self.set(
                                main,
                                i,
                                Role {
                                    dance: None,
                                    mirror: true,
                                },
                                None,
                            );
                        }
                        if let Some(own) = self.slots.get(i).and_then(|s| s.own.clone()) {
                            let f = role.dance.clone();
                            if ui.selectable_label(!role.mirror, "its own").clicked() {
                                self.set(
                                    main,
                                    i,
                                    Role {
                                        dance: f.clone(),
                                        mirror: false,
                                    },
                                    Some(own.clone()),
                                );
                            }
                            if ui.selectable_label(role.mirror, "its own, mirrored").clicked() {
                                self.set(main, i, Role { dance: f, mirror: true }, Some(own));
                            }
                        }
                    });
                if ui
                    .small_button("load")
                    .on_hover_text("Give this robot the dance in the path field below")
                    .clicked()
                {
                    let path = PathBuf::from(self.own_path.trim());
                    match crate::choreo::load(&path) {
                        Ok(d) => {
                            let name = path.display().to_string();
                            self.set(
                                main,
                                i,
                                Role {
                                    dance: Some(name),
                                    mirror: false,
                                },
                                Some(d),
                            );
                            status = Some(format!("{who} dances {}", path.display()));
                        }
                        Err(e) => status = Some(format!("not loaded: {e}")),
                    }
                }
            });
        }
        ui.horizontal(|ui| {
            let label = ui.label("dance:");
            ui.text_edit_singleline(&mut self.own_path).labelled_by(label.id);
        });
        ui.horizontal(|ui| {
            let label = ui.label("show:");
            ui.text_edit_singleline(&mut self.show_path).labelled_by(label.id);
        });
        ui.horizontal(|ui| {
            if ui
                .button("Save show")
                .on_hover_text("The roles, beside the main dance's file")
                .clicked()
            {
                let show_path = PathBuf::from(self.show_path.trim());
                status = Some(match main_path {
                    None => "save the dance first: the show names its file".into(),
                    Some(dp) => match self.to_show(&show_path, dp).save(&show_path) {
                        Ok(()) => format!("show saved: {}", show_path.display()),
                        Err(e) => format!("show not saved: {e}"),
                    },
                });
            }
            if ui.button("Open show").clicked() {
                open = Some(PathBuf::from(self.show_path.trim()));
            }
        });
        (status, open)
    }
}

/// The colour square of formation place `place` (grey when `dim`), as the
/// 3D view, the phase circle and the list draw it.
pub fn swatch(ui: &mut egui::Ui, place: usize, dim: bool) {
    let (rect, _) = ui.allocate_exact_size(egui::vec2(12.0, 12.0), egui::Sense::hover());
    ui.painter().rect_filled(rect, 2.0, place_colour(place, dim));
}

/// Formation place `place`'s colour for egui.
pub fn place_colour(place: usize, dim: bool) -> egui::Color32 {
    let c = crate::render::robot_color(place, dim);
    egui::Color32::from_rgb((c[0] * 255.0) as u8, (c[1] * 255.0) as u8, (c[2] * 255.0) as u8)
}

/// `target` relative to the folder of `from` when it lies inside it, else as given.
fn relative(from: &Path, target: &Path) -> String {
    let dir = from.parent().unwrap_or_else(|| Path::new(""));
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (d, t) = (abs(dir), abs(target));
    t.strip_prefix(&d).unwrap_or(&t).display().to_string()
}
