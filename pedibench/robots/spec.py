"""Per-robot constants, kept apart from simulation code.

A new quadruped from example-robot-data is a new ``RobotSpec`` here, not an
edit elsewhere: the URDF is the single kinematic and inertial truth, and the
spec only names things in it and adds what the URDF lacks (PD gains, which
leg pedipulates, where the nominal pose comes from).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pedibench.core.errors import UnknownNameError


@dataclass(frozen=True)
class RobotSpec:
    """Names and constants of one quadruped.

    ``legs`` fixes the pedibench leg order; joint vectors everywhere in
    pedibench (states, commands, policies) use ``joint_names`` order, which is
    leg-major in ``legs`` order. Pinocchio's own order is mapped by name.
    """

    name: str
    display_name: str  # for people: tables, captions
    erd_dir: str  # folder under example-robot-data/robots/
    urdf: str  # path inside erd_dir
    srdf: str | None
    legs: tuple[str, ...]  # e.g. ("LF", "RF", "LH", "RH")
    joint_suffixes: tuple[str, ...]  # per leg, proximal to distal
    foot_frame_suffix: str  # foot frame = f"{leg}_{suffix}" in the URDF
    swing_leg: str  # the leg that pedipulates
    srdf_pose: str | None = "standing"  # SRDF group_state holding the nominal pose
    nominal_joint_pos_rad: tuple[tuple[str, float], ...] = ()  # used when srdf_pose is None
    # Joint PD run inside the simulator (``RobotModel._add_actuators``); the stand controller adds the
    # static gravity feed-forward (``pedibench.control.stand.static_stance_torques``) on top.
    kp_nm_per_rad: float = 400.0
    kd_nm_s_per_rad: float = 10.0
    base_collision_links: tuple[str, ...] = ("base",)  # contact of these with the ground = fall
    foot_geom_keyword: str = "FOOT"
    # Foot contact. None: the URDF's lowest collision sphere on the foot's parent body is the foot (ANYmal C).
    # A radius: the URDF foot collision (a mesh) is replaced by a sphere of this radius centred at the
    # foot frame, in both models (``RobotModel``), so that every foot is a sphere the contact logic knows.
    foot_sphere_radius_m: float | None = None
    # Vertical distance (m) from the foot frame up to the foot-sphere centre, as task-scene scripts aim
    # with it (pedibench.harness.scenes); 0 where the foot frame is the sphere centre.
    foot_frame_to_sphere_centre_m: float = 0.0
    # The spawn height probes the terrain this far around each foot frame (sphere radius + offset), m.
    foot_probe_radius_m: float = 0.05
    # Size of the robot relative to ANYmal C, the robot the experiments were written for
    # (experiments/README.md): lengths in experiment files (targets, terrain, scene layout) are
    # multiplied by ``length_scale``, masses and forces by ``mass_scale``. Exactly 1.0 for ANYmal C.
    length_scale: float = 1.0  # nominal standing base height over ANYmal C's
    mass_scale: float = 1.0  # total mass over ANYmal C's
    # The three-leg stance posture (pedibench.control.stance): swing-foot lift and CoM margin in the support triangle.
    stance_lift_m: float = 0.08
    stance_margin_m: float = 0.06
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(f"{leg}_{s}" for leg in self.legs for s in self.joint_suffixes)

    @property
    def foot_frames(self) -> tuple[str, ...]:
        return tuple(self.foot_frame(leg) for leg in self.legs)

    def foot_frame(self, leg: str) -> str:
        return f"{leg}_{self.foot_frame_suffix}"

    @property
    def swing_foot_frame(self) -> str:
        return self.foot_frame(self.swing_leg)

    @property
    def swing_joint_names(self) -> tuple[str, ...]:
        return tuple(self.joint_names[i] for i in self.leg_joint_indices(self.swing_leg))

    def is_knee_joint(self, joint_name: str) -> bool:
        return joint_name in self.knee_joint_names

    @property
    def swing_index(self) -> int:
        return self.legs.index(self.swing_leg)

    @property
    def stance_indices(self) -> tuple[int, ...]:
        """Leg indices (``legs`` order) of the three stance feet."""
        return tuple(i for i, leg in enumerate(self.legs) if leg != self.swing_leg)

    @property
    def stance_legs(self) -> tuple[str, ...]:
        return tuple(leg for leg in self.legs if leg != self.swing_leg)

    def leg_joint_indices(self, leg: str) -> tuple[int, ...]:
        i = self.legs.index(leg)
        n = len(self.joint_suffixes)
        return tuple(range(i * n, (i + 1) * n))

    # Sizes: code outside this module uses these, never the literals 4 / 12 / 18.
    @property
    def n_legs(self) -> int:
        return len(self.legs)

    @property
    def n_joints(self) -> int:
        return len(self.legs) * len(self.joint_suffixes)

    @property
    def nv(self) -> int:
        """Generalised velocities: free-flyer (6) + joints."""
        return 6 + self.n_joints

    @property
    def nq(self) -> int:
        """Generalised coordinates: position (3) + quaternion (4) + joints."""
        return 7 + self.n_joints

    # Joint roles: every leg is hip abduction -> hip flexion -> knee (``joint_suffixes`` order).
    def hip_abduction_joint(self, leg: str) -> str:
        return f"{leg}_{self.joint_suffixes[0]}"

    def hip_flexion_joint(self, leg: str) -> str:
        return f"{leg}_{self.joint_suffixes[1]}"

    def knee_joint(self, leg: str) -> str:
        return f"{leg}_{self.joint_suffixes[2]}"

    @property
    def knee_joint_names(self) -> tuple[str, ...]:
        return tuple(self.knee_joint(leg) for leg in self.legs)


ANYMAL_C = RobotSpec(
    name="anymal_c",
    display_name="ANYmal C",
    erd_dir="anymal_c_simple_description",
    urdf="urdf/anymal.urdf",
    srdf="srdf/anymal.srdf",
    legs=("LF", "RF", "LH", "RH"),
    joint_suffixes=("HAA", "HFE", "KFE"),
    foot_frame_suffix="FOOT",
    swing_leg="RF",
    # kp 400 / kd 10 holds the SRDF standing pose within ~1 cm with the stand
    # controller's gravity feed-forward (REFERENCE.md: 80/2 lets the base sink 30 cm).
    kp_nm_per_rad=400.0,
    kd_nm_s_per_rad=10.0,
    base_collision_links=("base",),
    foot_frame_to_sphere_centre_m=0.02,  # its 3 cm foot sphere's centre sits ~2 cm above the FOOT frame
    foot_probe_radius_m=0.05,  # 3 cm sphere + ~2 cm offset of its centre from the FOOT frame
    length_scale=1.0,
    mass_scale=1.0,
    stance_lift_m=0.08,
    stance_margin_m=0.06,
)

GO2 = RobotSpec(
    name="go2",
    display_name="Unitree Go2",
    erd_dir="go2_description",
    urdf="urdf/go2.urdf",
    srdf="srdf/go2.srdf",
    legs=("FL", "FR", "RL", "RR"),
    joint_suffixes=("hip_joint", "thigh_joint", "calf_joint"),
    foot_frame_suffix="foot",
    swing_leg="FR",
    # With the stand controller's gravity feed-forward, kp / kd 30 / 0.8, 60 / 1.5 and 100 / 2 all held
    # the SRDF standing pose on flat ground (5 s: base 1.4 mm below nominal, joints within 0.008 rad).
    # 60 / 1.5 gives about ANYmal C's
    # stiffness per weight x height (60 / (16.1 kg g 0.335 m) = 1.1 /rad, ANYmal C 400 / ... = 1.4 /rad).
    kp_nm_per_rad=60.0,
    kd_nm_s_per_rad=1.5,
    base_collision_links=("base",),
    foot_geom_keyword="foot",
    # The shipped foot_convex.stl spans 19-26 mm around the foot frame, its lowest point 23 mm below it
    # (tests/test_go2.py): a 23 mm sphere at the foot frame touches the ground where the mesh does.
    foot_sphere_radius_m=0.023,
    foot_frame_to_sphere_centre_m=0.0,  # the URDF foot frame is the foot's centre
    foot_probe_radius_m=0.03,  # the 23 mm sphere plus a margin
    # 0.335 m / 0.541 m standing base heights and 16.09 kg / 52.13 kg (tests/test_go2.py checks both).
    length_scale=0.62,
    mass_scale=0.31,
    stance_lift_m=0.05,  # ANYmal C's 0.08 x length_scale
    # Margin 0.05 m of the stance triangle's 0.104 m inradius (ANYmal C: 0.06 of 0.171): relatively more
    # than ANYmal C's, as Go2's swing leg is 14 % of its mass (12 %) and swings it further; at 0.037 m
    # (0.06 x length_scale) fixed_base_ik lost a stance foot on 5 of 8 close-range targets.
    stance_margin_m=0.05,
)

ROBOTS: dict[str, RobotSpec] = {ANYMAL_C.name: ANYMAL_C, GO2.name: GO2}
DEFAULT_ROBOT = ANYMAL_C.name


def get_robot_spec(name: str) -> RobotSpec:
    try:
        return ROBOTS[name]
    except KeyError:
        raise UnknownNameError("robot", name, ROBOTS) from None
