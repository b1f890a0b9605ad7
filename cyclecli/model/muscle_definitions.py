"""What the 15 Neptune & Hull (1998) actuators are: their components, representatives, Table 1 and its departures.

Data tables read by the offline generator :mod:`cyclecli.model.build_muscle_data` (which writes them into
``cyclecli/model/data/muscles_neptune_hull_1998.json``; nothing at run time reads this module). The reasons per
actuator are in the tables and in docs/muscle-model.md section 1.1.

References
----------
Neptune RR, Hull ML (1998) J Biomech Eng 120:334-341 (Methods: equivalent muscles; Table 1).
Delp SL et al. (1990) IEEE Trans Biomed Eng 37:757-767.
"""

from __future__ import annotations

ACTUATOR_COMPONENTS = {
    "iliacus": ("iliacus_r",),
    "psoas": ("psoas_r",),
    "gluteus_maximus": ("glut_max1_r", "glut_max2_r", "glut_max3_r"),
    "adductor_magnus": ("add_mag1_r", "add_mag2_r", "add_mag3_r"),
    "vastus_medialis": ("vas_med_r",),
    "vastus_intermedius": ("vas_int_r",),
    "vastus_lateralis": ("vas_lat_r",),
    "medial_hamstrings": ("semimem_r", "semiten_r"),
    "biceps_femoris_long": ("bifemlh_r",),
    "soleus": ("soleus_r",),
    "other_plantarflexors": ("tib_post_r", "flex_dig_r", "flex_hal_r", "per_brev_r", "per_long_r"),
    "biceps_femoris_short": ("bifemsh_r",),
    "gastrocnemius": ("med_gas_r", "lat_gas_r"),
    "rectus_femoris": ("rect_fem_r",),
    "tibialis_anterior": ("tib_ant_r",),
}
"""gait2392 muscles lumped into each actuator of :data:`cyclecli.conventions.MUSCLE_NAMES` (its group:
:data:`cyclecli.conventions.MUSCLE_GROUPS`): the muscles an equivalent actuator stands for."""

REPRESENTATIVES = {
    # actuator: (gait2392 muscle whose line of action the actuator rides, why)
    "iliacus": ("iliacus_r", "by name; Table 1 Lopt/Lts/pennation 0.100/0.090/7 = Delp iliacus"),
    "psoas": ("psoas_r", "by name; Table 1 Lopt/pennation 0.104/8 = Delp psoas (Lts 0.130: SIMM leg 0.113, "
                         "gait2392 0.160)"),
    "gluteus_maximus": ("glut_max3_r", "Table 1 0.144/0.145/5 = Delp gluteus maximus 3 (gait2392 Lts; "
                                       "GMAX1 0.142/0.125, GMAX2 0.147/0.127/0)"),
    "adductor_magnus": ("add_mag3_r", "Table 1 0.131/0.260/5 = Delp adductor magnus 3 (ADM1 0.087/0.060, "
                                      "ADM2 0.121/0.130)"),
    "vastus_medialis": ("vas_med_r", "VAS-3 (0.087/0.081/3) fits no Delp vastus path; vastus medialis with "
                                     "Delp's tendon slack length 0.126 m (TABLE1_DEPARTURES)"),
    "vastus_intermedius": ("vas_int_r", "VAS-2 (0.087/0.157/3): Lopt and pennation = Delp vastus intermedius"),
    "vastus_lateralis": ("vas_lat_r", "VAS-1 (0.087/0.221/3) fits no Delp vastus path; vastus lateralis "
                                      "with a proximal origin (path_offset_m)"),
    "medial_hamstrings": ("semimem_r", "Table 1 0.080/0.359/15 = Delp semimembranosus (semitendinosus "
                                       "0.201/0.262/5)"),
    "biceps_femoris_long": ("bifemlh_r", "by name; Table 1 0.109/0.341/0 = Delp biceps femoris long head"),
    "soleus": ("soleus_r", "by name; Table 1 0.030/0.268/25 = Delp soleus"),
    "other_plantarflexors": ("tib_post_r", "Table 1 0.031/0.310/12 = Delp tibialis posterior (the largest of "
                                           "the five; FDL 0.034/0.400, FHL 0.043/0.380, PB 0.050/0.161, "
                                           "PL 0.049/0.345)"),
    "biceps_femoris_short": ("bifemsh_r", "by name; Table 1 0.173/0.100/23 = Delp biceps femoris short head"),
    "gastrocnemius": ("med_gas_r", "Table 1 0.045/0.408/17 = Delp medial gastrocnemius (lateral 0.064/0.385/8)"),
    "rectus_femoris": ("rect_fem_r", "by name; Table 1 0.084/0.346/5 = Delp rectus femoris"),
    "tibialis_anterior": ("tib_ant_r", "by name; Table 1 0.098/0.223/5 = Delp tibialis anterior"),
}
"""The representative of each equivalent actuator (NH98 Methods: each equivalent muscle is one muscle's line of
action with the isometric force adjusted so that its torque-angle curve matches the summed curves of the lumped
muscles): the Delp (1990) muscle whose optimal fibre length, tendon slack length and pennation the actuator's
Table 1 row repeats. Its gait2392 path is the actuator's path."""

PATH_OFFSETS_M = {
    "vastus_lateralis": (0.221 - 0.157, "VAS-1: Table 1 Lts 0.221 m minus Delp vastus lateralis Lts 0.157 m. A "
                                        "line of action with a proximal origin: the femur-fixed first segment "
                                        "of the Delp path extended 0.064 m proximally (origin at about "
                                        "(-0.014, -0.124, 0.030) m in the femur frame, the upper lateral shaft "
                                        "below the greater trochanter, within the vastus lateralis origin), "
                                        "which lengthens L by 0.064 m and leaves the moment arms Delp's. An "
                                        "insertion at the tibial tuberosity was tested and rejected: Delp's "
                                        "moving insertion turns about a tibia point 0.096 m away, which would "
                                        "put VAS-1's fibres at 1.2-1.7 l_o over the cycle."),
}
"""Constant musculotendon-length offsets (m, unscaled leg) of actuators whose line of action extends or shortens
the representative's path in a femur- or tibia-fixed segment (the moment arms are unchanged). VAS-3 has none:
see :data:`TABLE1_DEPARTURES`."""

TABLE1_DEPARTURES = {
    "vastus_medialis": ("tendon_slack_length_m", 0.126,
                        "VAS-3 Lts 0.081 m -> 0.126 m (Delp vastus medialis). 0.087 + 0.081 m fits no Delp vastus "
                        "path (fibres 1.39-1.92 l_o over the cycle on vastus medialis). A line of action with a "
                        "distal origin 0.045 m down the femur-fixed first segment would fit it and is mechanically "
                        "the same as Delp's 0.126 m but for 1.5 mm of tendon stretch at F0; with the 0.081 m tendon "
                        "the fibre ODE is too stiff for the 1 ms RK4 step (time constant ~0.25 ms at zero "
                        "activation: 292 N RMS force error against a 0.25 ms step, 9 J energy residual per "
                        "revolution), so Delp's slack length is used for this one number."),
}
"""The Table 1 numbers that are not in force, (key, value used, reason) per actuator (docs/model.md departures)."""


NH98_TABLE1 = {
    # actuator: (Table 1 row, peak isometric force N, optimal fibre length m, tendon slack length m, pennation deg)
    "biceps_femoris_short": ("BF-short", 502.0, 0.173, 0.100, 23.0),
    "gastrocnemius": ("GAS", 2225.0, 0.045, 0.408, 17.0),
    "adductor_magnus": ("Adductor Magnus", 1250.0, 0.131, 0.260, 5.0),
    "gluteus_maximus": ("Gluteus Maximus", 1250.0, 0.144, 0.145, 5.0),
    "medial_hamstrings": ("Medial Hamstrings", 1698.0, 0.080, 0.359, 15.0),
    "biceps_femoris_long": ("Biceps Femoris Long", 896.0, 0.109, 0.341, 0.0),
    "iliacus": ("Iliacus", 788.0, 0.100, 0.090, 7.0),
    "psoas": ("Psoas", 625.0, 0.104, 0.130, 8.0),
    "rectus_femoris": ("RF", 974.0, 0.084, 0.346, 5.0),
    "soleus": ("Soleus", 3549.0, 0.030, 0.268, 25.0),
    "other_plantarflexors": ("Other Plantarflexors", 3250.0, 0.031, 0.310, 12.0),
    "tibialis_anterior": ("TA", 1375.0, 0.098, 0.223, 5.0),
    # VAS-1/2/3: NH98 give no order. Mapped by the order of the Delp (1990) tendon slack lengths (VM 0.126 <
    # VI 0.136 < VL 0.157 m), which minimises the squared slack-length change; the alternative that keeps VL's
    # exact 0.157 m (VAS-2 -> VL, VAS-1 -> VI, VAS-3 -> VM) is discussed in docs/muscle-model.md. VAS-1 and VAS-3
    # fit no Delp vastus path: VAS-1 has a path offset (PATH_OFFSETS_M), VAS-3 Delp's slack (TABLE1_DEPARTURES).
    "vastus_lateralis": ("VAS-1", 2125.0, 0.087, 0.221, 3.0),
    "vastus_intermedius": ("VAS-2", 2125.0, 0.087, 0.157, 3.0),
    "vastus_medialis": ("VAS-3", 2125.0, 0.087, 0.081, 3.0),
}
"""Neptune & Hull (1998) Table 1 ("Musculotendon actuator parameters per leg"), typed from the paper, mapped to
our actuators (the paper's row name first)."""


TABLE1_ATTRIBUTION = ("parameter_sets.neptune_hull_1998 (the default) is Table 1 of Neptune & Hull (1998); the "
                      "Delp (1990) values lumped into the 15 actuators (the actuators table) are kept as "
                      "parameter_sets.delp1990 for comparison. Each actuator rides the Delp (gait2392) path of its "
                      "representative muscle (actuators.*.representative), VAS-1 with a constant offset; VAS-3's "
                      "tendon slack length is Delp's (parameter_sets.neptune_hull_1998.muscles.vastus_medialis."
                      "departure).")
"""Attribution of the parameter tables (``attribution.table1`` of the data file)."""
