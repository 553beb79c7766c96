# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Fusion of motion and MRI data (paper §4, Figs. 13–18)
#
# The paper's §4 adds MRI to the marker model. The bones are segmented in the image stack, functional landmarks
# (femoral-head centre, knee and ankle axes, pelvic spines) are fitted to the bone surfaces, and the landmarks are
# registered to the marker model. There they are blended with the motion-capture estimates by Gaussian error
# interpolation. This notebook goes through each step:
#
# 1. a synthetic subject and its **MRI phantom** (`mobilebody.synthetic.mri`), an image stack of the STAPLE ICL-MRI
#    bones placed on the subject's skeleton, so the true landmarks are known;
# 2. **segmentation** of the stack into bone surfaces (`mobilebody.mri.segment_bones`);
# 3. **fitting** of spheres, superquadrics and cylinders to get the landmarks (`mobilebody.mri.extract_landmarks`);
# 4. the landmark **errors** against the phantom's truth;
# 5. the same fits on **real bones** (STAPLE ICL-MRI, OpenSim femur) against their published references;
# 6. **registration and fusion** of the MRI hip centre and femur length into MobileBody
#    (`mobilebody.mri.fusion`);
# 7. the **knee angles** with and without fusion (the idea of the paper's Fig. 18);
# 8. a second, **flexed-knee scan**, whose bones registered onto the extended scan's give the knee's coupled
#    ab/adduction and rotation (`mobilebody.mri.registration.knee_coupling`), and the knee angles with it;
# 9. the **knee and ankle axes**: the MRI's tibial torsion fused with the markers' axis turns;
# 10. the MRI bones carried through the walk;
# 11. the **whole chain from a DICOM series**: the scan read back through the library's MRI reader, its landmarks,
#     the model with bone-scaled segment inertias and the foot's prior (eq. 25 on known truth), and the walk.
#
# Units: the phantom's scanner frame is the subject's true pelvis frame at the first static frame (X anterior,
# Y left, Z up, orientation code `"ALS"`). Positions are in metres in the code and in mm in the printouts.

# %%
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import display

from mobilebody.synthetic import generate
from mobilebody.synthetic.mri import PHANTOM_ORIENTATION, mri_phantom

session = generate(3, strides=6)
phantom = mri_phantom(session)          # voxelises five bones; takes a few seconds
image, spacing, origin = phantom.image, phantom.spacing, phantom.origin
nz, ny, nx = image.shape
print(f"image {image.shape} (Z, Y, X), voxel {spacing[0] * 1000:.0f} × {spacing[1] * 1000:.0f} × "
      f"{spacing[2] * 1000:.0f} mm, dtype {image.dtype}")


def axis_mm(axis: int) -> tuple[float, float]:
    """Voxel-edge limits of image axis ``axis`` (0 = x, 1 = y, 2 = z of the scanner frame), mm."""
    n = (nx, ny, nz)[axis]
    return (origin[axis] - spacing[axis] / 2) * 1000, (origin[axis] + (n - 0.5) * spacing[axis]) * 1000


def index(point: np.ndarray, axis: int) -> int:
    """Index of the voxel layer along ``axis`` that contains ``point`` (m)."""
    return int(round((point[axis] - origin[axis]) / spacing[axis]))


truth = phantom.landmarks
i_hip = index(truth["RHJC"], 0)         # coronal slice (constant X) through the true right hip centre
k_hip = index(truth["RHJC"], 2)         # axial slice (constant Z) through it

# %% [markdown]
# ## 1. The MRI phantom
#
# The contrast is T1-like: marrow bright, cortical shell dark, soft tissue grey, air black, with partial volume
# and noise. The coronal slice is shown as seen from the front (the subject's right on the left of the image, as
# radiologists view it). The axial slice is seen from below with anterior up. Both slices pass through the true
# right hip centre (+).

# %%
(x0, x1), (y0, y1), (z0, z1) = axis_mm(0), axis_mm(1), axis_mm(2)
fig, (ax_cor, ax_ax) = plt.subplots(1, 2, figsize=(11, 6.5), gridspec_kw={"width_ratios": [1.0, 1.3]})
ax_cor.imshow(image[:, :, i_hip], cmap="gray", origin="lower", extent=[y0, y1, z0, z1])
ax_cor.set_title(f"coronal slice X = {(origin[0] + i_hip * spacing[0]) * 1000:.0f} mm", fontsize=9)
ax_cor.set_xlabel("Y, left (mm)")
ax_cor.set_ylabel("Z, superior (mm)")
ax_ax.imshow(image[k_hip].T, cmap="gray", origin="lower", extent=[y0, y1, x0, x1])
ax_ax.set_title(f"axial slice Z = {(origin[2] + k_hip * spacing[2]) * 1000:.0f} mm", fontsize=9)
ax_ax.set_xlabel("Y, left (mm)")
ax_ax.set_ylabel("X, anterior (mm)")
for name in ("RHJC", "LHJC", "RKJC", "RAJC"):
    p = truth[name] * 1000
    ax_cor.plot(p[1], p[2], "+", color="tab:red", ms=9)
    ax_cor.annotate(name, (p[1], p[2]), color="tab:red", fontsize=7, xytext=(4, 4), textcoords="offset points")
ax_ax.plot(truth["RHJC"][1] * 1000, truth["RHJC"][0] * 1000, "+", color="tab:red", ms=9)
fig.suptitle("MRI phantom of synthetic subject 3 (STAPLE ICL-MRI bones on its skeleton, static pose)")
fig.tight_layout()

# %% [markdown]
# ## 2. Segmentation
#
# `segment_bones` thresholds the marrow (Otsu), fills each slice, and labels the 3-D connected components. It
# names them by volume and position (femur, pelvis, tibia, talus, calcaneus, and `other` for what is left). The
# surface points are sub-voxel marrow edges pushed outward by the cortical thickness, plus the caps at the ends
# of the components. The edges sit at half the step from the marrow to the dark cortex (`seg.edge`), below the
# mask's threshold, which lies between marrow and soft tissue and would shrink the bones by a fifth of a voxel.

# %%
from mobilebody.mri import segment_bones

seg = segment_bones(image, spacing, origin)
print(f"marrow threshold {seg.threshold:.0f}, edge level {seg.edge:.0f}, cortical offset "
      f"{seg.cortical_thickness * 1000:.1f} mm")
print(f"{'component':10} {'volume (cm³)':>13} {'z range (mm)':>18}")
for c in seg.components:
    print(f"{c['name']:10} {c['volume'] * 1e6:13.1f} {c['z_min'] * 1000:8.0f} … {c['z_max'] * 1000:5.0f}")
print("surface points:", ", ".join(f"{k} {len(v)}" for k, v in seg.surfaces.items()))

# %%
femur_points = seg.surfaces["femur"]
fig = plt.figure(figsize=(12, 6))
ax3d = fig.add_subplot(1, 2, 1, projection="3d")
sub = femur_points[np.random.default_rng(0).choice(len(femur_points), min(4000, len(femur_points)), replace=False)]
ax3d.scatter(*(sub.T * 1000), s=0.5, c=sub[:, 2], cmap="viridis")
ax3d.set_title("(a) scatter plot of the segmented femur (cf. Fig. 13a)", fontsize=9)
ax3d.set_xlabel("X (mm)", fontsize=7)
ax3d.set_ylabel("Y (mm)", fontsize=7)
ax3d.set_zlabel("Z (mm)", fontsize=7)
ax3d.set_box_aspect(np.ptp(sub, axis=0))
ax3d.tick_params(labelsize=6)

ax = fig.add_subplot(1, 2, 2)
ax.imshow(image[k_hip].T, cmap="gray", origin="lower", extent=[y0, y1, x0, x1])
ys = (origin[1] + spacing[1] * np.arange(ny)) * 1000
xs = (origin[0] + spacing[0] * np.arange(nx)) * 1000
z_slice = origin[2] + k_hip * spacing[2]
for bone, line, dots in (("femur", "tab:orange", "yellow"), ("pelvis", "tab:blue", "cyan")):
    ax.contour(ys, xs, seg.masks[bone][k_hip].T.astype(float), levels=[0.5], colors=line, linewidths=1.2)
    pts = seg.surfaces[bone]
    near = pts[np.abs(pts[:, 2] - z_slice) < spacing[2] / 2] * 1000
    ax.plot(near[:, 1], near[:, 0], "o", color=dots, ms=2, mew=0)
    ax.plot([], [], "-", color=line, label=f"{bone}: marrow mask")
    ax.plot([], [], "o", color=dots, ms=4, label=f"{bone}: surface points")
ax.set_xlim(truth["RHJC"][1] * 1000 - 70, truth["RHJC"][1] * 1000 + 90)
ax.set_ylim(truth["RHJC"][0] * 1000 - 70, truth["RHJC"][0] * 1000 + 70)
ax.set_title(f"(b) segmentation of the axial slice Z = {z_slice * 1000:.0f} mm (right hip)", fontsize=9)
ax.set_xlabel("Y, left (mm)")
ax.set_ylabel("X, anterior (mm)")
ax.legend(fontsize=7, loc="lower right")
fig.tight_layout()

# %% [markdown]
# The marrow mask lies on the inner edge of the dark cortical ring. The surface points, offset outward by the
# cortical thickness, lie on its outer edge, which is the bone surface that the landmark fits need.
#
# ## 3. Fitting the landmarks
#
# `extract_landmarks` fits the landmarks of each bone:
#
# * **femur**: a robust sphere on the head (and, as in the paper's Fig. 13, a superquadric as a second estimate of
#   its centre), the shaft axis from cross-section centres, a cylinder on the posterior condyles for the knee axis,
#   the centre between the condyles on that axis, and the femur length from the head centre to the condyle
#   centre;
# * **pelvis**: the ASIS and PSIS as tips of the ilium, and spheres in both acetabula (seeded by the femoral
#   head) as hip centres;
# * **tibia / foot**: a cylinder on the talar trochlea for the ankle axis and centre (with the segmentation's
#   normals, the axis from the dome's faces between slices alone: a 4 mm slice's in-plane edge smears across the
#   shallow dome, and the axis followed the slices' terraces; the radius and centre from all points about that
#   axis); the contact points of the heel and the fore foot; and the joint line between hind and mid foot (Chopart): from the talonavicular joint
#   to the calcaneocuboid joint, each the middle of the facets facing each other across the joint. The axis
#   between mid and fore foot (Lisfranc) needs the cuneiforms and metatarsal bases one by one, which the
#   segmentation fuses into one fore-foot body, so it is not extracted.
#
# Every landmark carries the fit it comes from and an uncertainty (m, or rad for axes). The fusion turns these
# uncertainties into weights.

# %%
from mobilebody.mri import extract_landmarks
from mobilebody.mri.landmarks import orientation_matrix
from mobilebody.report.mri import bone_landmarks_figure, head_fit_figure

lm = extract_landmarks(seg.surfaces, "R", PHANTOM_ORIENTATION, seg.normals)
M = orientation_matrix(PHANTOM_ORIENTATION)       # scanner → patient axes (the identity for "ALS")
for bone, marks in lm.items():
    print(f"{bone}:")
    for name, mark in marks.landmarks.items():
        if mark.kind == "length":
            continue
        value = mark.value * 1000 if mark.kind == "point" else mark.value
        unit, sd = ("mm", mark.uncertainty * 1000) if mark.kind == "point" else ("", np.degrees(mark.uncertainty))
        print(f"  {name:34} {mark.kind:5} ({', '.join(f'{v:7.3f}' if mark.kind == 'axis' else f'{v:7.1f}' for v in value)})"
              f" {unit:2} ± {sd:.2f}{'°' if mark.kind == 'axis' else ' mm'}  [{mark.method}]")

# %%
head_fit_figure(seg.surfaces["femur"], lm["femur"], M, "phantom femoral head")

# %%
for bone, points in (("pelvis", seg.surfaces["pelvis"]), ("femur", seg.surfaces["femur"]),
                     ("tibia", seg.surfaces["tibia"])):
    display(bone_landmarks_figure(points, lm[bone], M, f"phantom {bone}: functional landmarks"))

# %% [markdown]
# ## 4. Landmark errors against the phantom's truth
#
# Points are compared in the scanner frame (3-D distance). Axes are compared by the angle between the lines,
# regardless of direction. The last column gives the uncertainty that the fit states for itself.

# %%
def axis_angle(a, b) -> float:
    """Angle (°) between two lines (direction-free)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.degrees(np.arccos(min(1.0, abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b)))))


rows = [("femur", "femoral_head_centre", "RHJC"), ("femur", "femoral_head_centre_superquadric", "RHJC"),
        ("pelvis", "RHJC", "RHJC"), ("pelvis", "LHJC", "LHJC"), ("femur", "condyle_centre", "RKJC"),
        ("foot", "ankle_centre", "RAJC"), ("pelvis", "RASIS", "RASIS"), ("pelvis", "LASIS", "LASIS"),
        ("pelvis", "RPSIS", "RPSIS"), ("pelvis", "LPSIS", "LPSIS"), ("femur", "knee_axis", "knee_axis"),
        ("tibia", "knee_axis", "knee_axis"), ("foot", "ankle_axis", "ankle_axis"),
        ("foot", "talonavicular_centre", "talonavicular_centre"),
        ("foot", "calcaneocuboid_centre", "calcaneocuboid_centre"), ("foot", "chopart_axis", "chopart_axis"),
        ("femur", "femoral_head_radius", "femoral_head_radius"), ("femur", "femur_length", "femur_length")]
print(f"{'MRI landmark':40} {'truth':20} {'error':>9} {'stated σ':>9}")
for bone, name, key in rows:
    mark = lm[bone].landmarks[name]
    if mark.kind == "axis":
        error, sd, unit = axis_angle(mark.value, truth[key]), np.degrees(mark.uncertainty), "°"
    elif mark.kind == "point":
        error, sd, unit = np.linalg.norm(mark.value - truth[key]) * 1000, mark.uncertainty * 1000, "mm"
    else:
        error, sd, unit = (float(mark.value) - float(truth[key])) * 1000, mark.uncertainty * 1000, "mm"
    print(f"{bone + '.' + name:40} {key:20} {error:6.2f} {unit:2} {sd:6.2f} {unit}")

# %% [markdown]
# The femoral-head centre is the best landmark. The head is a nearly spherical, well-sampled surface, and the
# sphere and superquadric centres lie within a fraction of a millimetre of the truth. The condyle centre is as
# good. The acetabular spheres (the hip centres seen from the pelvis) are within a millimetre, the ankle centre
# about 1.3 mm off. The femur length, which the fusion uses, is the distance between two well-determined points and
# is within a millimetre. The ASIS are 0.5 and 0.6 mm off, inside their stated 2 mm. The PSIS are the weakest
# points, 1.5 and 1.0 mm off (stated 3 mm). In the direction that defines the tip, the posterior crest is a
# broad, nearly flat prominence: its top millimetre spans some 20 mm along the crest, so the tip is a mean over
# the surface near the extreme. The truth is the same definition on the phantom bone's surface, sampled evenly by
# area; the segmentation samples contours every 4 mm slice and 2 mm pixel, so each point weighs the area it
# stands for (one over the points within 6 mm). Unweighted, the few points near the top of each slice carried the
# tip, which jumped between slices: 2.7 and 3.5 mm off on this subject. The thin plate's top, a face too narrow
# for the caps' interior, is sampled too; without it up to 5 mm of the crest's height was missing. The Chopart
# joint line's truth is, in the same way, its definition on the phantom's talus, calcaneus and fore-foot
# surfaces: each joint centre is the middle of the two facets that face each other across the joint. The
# segmented facets lie behind and in front of the bones' (the segmentation erodes both), so their middle keeps its
# place: the talonavicular centre is 0.5 mm off, the calcaneocuboid centre 0.9 mm and the axis between them 0.4°.
#
# The stated σ carries a floor for the segmentation's systematic error, which a fit's own scatter does not see:
# 0.5 mm on a fitted centre or radius, 1.5° on a fitted joint axis. The points' σ is then about right. The axes
# are still optimistic: the knee axis from the condyle cylinder is 2.3° off against its 1.5°, and the tibial
# plateau axis 3.6° against 2.9°. The ankle axis is within its σ here (0.8°), but on other subjects it is up to
# 5° off, although the same fit on the undeformed ICL
# bones agrees with STAPLE to well under a degree (section 5). A likely cause is that the phantom deforms the
# shank to carry the subject's oblique ankle axis, and that the talus is thinly sampled (a few hundred points on
# 4 mm slices), but this notebook does not resolve it. The fusion below uses the two axes only through the
# angle between them about the shank (section 9), for which the 1.5° of each is about right.
#
# ## 5. Real bones: STAPLE ICL-MRI and the OpenSim femur
#
# The same fits on MRI-segmented surfaces of a real subject (STAPLE's ICL-MRI, RAS frame, mm) and on OpenSim's
# generic femur (body frame, `"ASR"`: x anterior, y superior, z right), compared with the references. STAPLE's
# published joint centres and axes come from its own fitting (data/staple-icl-mri/README.md). The OpenSim femur's
# origin is the hip centre (data/opensim-models/README.md).

# %%
from mobilebody.datasets import data_dir
from mobilebody.mri.sources import load_mri_source
from mobilebody.report.mri import landmark_figures

icl = load_mri_source(data_dir() / "staple-icl-mri" / "npz", "RAS")
osim = load_mri_source(data_dir() / "opensim-models" / "Geometry" / "femur_r.vtp", "ASR")
print("ICL surfaces:", ", ".join(f"{k} {len(v)}" for k, v in icl.surfaces.items()))

STAPLE = {"hip": np.array([80.24, -26.64, 18.37]), "knee": np.array([66.34, -28.26, -409.45]),
          "ankle": np.array([53.76, -29.31, -833.90]), "knee_axis": np.array([0.9995, 0.0326, 0.0013]),
          "ankle_axis": np.array([0.877, -0.480, 0.006])}
real = [("ICL femur.femoral_head_centre", icl.landmarks["femur"].landmarks["femoral_head_centre"], "STAPLE hip", STAPLE["hip"]),
        ("ICL femur.femoral_head_centre_superquadric", icl.landmarks["femur"].landmarks["femoral_head_centre_superquadric"],
         "STAPLE hip", STAPLE["hip"]),
        ("ICL pelvis.RHJC (acetabulum)", icl.landmarks["pelvis"].landmarks["RHJC"], "STAPLE hip", STAPLE["hip"]),
        ("ICL femur.condyle_centre", icl.landmarks["femur"].landmarks["condyle_centre"], "STAPLE knee", STAPLE["knee"]),
        ("ICL foot.ankle_centre", icl.landmarks["foot"].landmarks["ankle_centre"], "STAPLE ankle", STAPLE["ankle"]),
        ("ICL femur.knee_axis", icl.landmarks["femur"].landmarks["knee_axis"], "STAPLE knee axis", STAPLE["knee_axis"]),
        ("ICL foot.ankle_axis", icl.landmarks["foot"].landmarks["ankle_axis"], "STAPLE ankle axis", STAPLE["ankle_axis"]),
        ("OpenSim femur.femoral_head_centre", osim.landmarks["femur"].landmarks["femoral_head_centre"], "origin", np.zeros(3)),
        ("OpenSim femur.femoral_head_centre_superquadric",
         osim.landmarks["femur"].landmarks["femoral_head_centre_superquadric"], "origin", np.zeros(3))]
print(f"\n{'MRI landmark':48} {'reference':18} {'error':>9}")
for label, mark, ref_name, ref in real:
    if mark.kind == "axis":
        print(f"{label:48} {ref_name:18} {axis_angle(mark.value, ref):6.2f} °")
    else:
        print(f"{label:48} {ref_name:18} {np.linalg.norm(mark.value * 1000 - ref):6.2f} mm")
for name, source in (("ICL", icl), ("OpenSim", osim)):
    marks = source.landmarks["femur"].landmarks
    print(f"{name} femoral head radius {float(marks['femoral_head_radius'].value) * 1000:.1f} mm, "
          f"femur length {float(marks['femur_length'].value) * 1000:.0f} mm")

# %%
icl_figures = landmark_figures(icl)
icl_figures["femoral_head_fit"]

# %%
icl_figures["femur_landmarks"]

# %% [markdown]
# On both real femurs the fitted head centre lies within a millimetre of the reference (the sphere within
# 0.4 mm of STAPLE's hip centre on the ICL femur). The knee and ankle centres are within a millimetre of STAPLE's,
# and the axes within a degree. The acetabular sphere, fitted to the pelvis alone, is about 2 mm from the hip
# centre, as on the phantom.
#
# ## 6. Registration and fusion
#
# The MRI landmarks are in the scanner frame, and the marker model works in the pelvis frame that Plug-in-Gait
# builds from the ASIS and PSIS markers. `mri_model` places virtual markers on the MRI pelvis (each spine plus
# the soft tissue and the marker radius), builds the same pelvis frame from them, and expresses the MRI hip
# centres in it. The mismatch between the virtual and the static trial's inter-ASIS distance and pelvic depth is
# added to the σ of the hip centres.
#
# `footup_with_mri` fits MobileBody twice. The first fit is the plain one: its hip centre comes from the centre
# transformation technique (CTT), and its σ is the scatter of the hip path in the pelvis frame. The hip centre
# and the femur and tibia lengths are then fused with the MRI values by inverse-variance weighting, and the fused
# values are held fixed in the second fit. Plug-in-Gait's regression hip centre (Davis) is shown for comparison.

# %%
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.kinematics.footup import footup
from mobilebody.kinematics.pig import hip_joint_centre_local
from mobilebody.mri.fusion import footup_with_mri, mri_model

params = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
mm = mri_model(lm, session.static, params, "R", PHANTOM_ORIENTATION)
pig = plug_in_gait(session.walk, params)
plain = footup(session.walk, params, static=session.static)
fused = footup_with_mri(session.walk, params, mm, static=session.static)
fusion = fused.model.mri_fusion["per_side"]["R"]

reg = mm.registration
print(f"registration: inter-ASIS virtual {reg['virtual_inter_asis_m'] * 1000:.1f} mm vs static "
      f"{reg['static_inter_asis_m'] * 1000:.1f} mm, pelvic depth virtual {reg['virtual_depth_m'] * 1000:.1f} mm vs "
      f"static {reg['static_depth_m'] * 1000:.1f} mm (mismatch {reg['geometry_mismatch_m'] * 1000:.1f} mm)")
print(f"MRI weight in the fused right hip centre: {fusion['hip_centre']['mri_weight']:.2f}\n")

true_hip = session.subject.hip_centre[1]          # right hip centre in the pelvis frame, m
hips = {"Plug-in-Gait (Davis)": (hip_joint_centre_local(params, "R"), np.nan),
        "MobileBody CTT": (plain.model.legs["R"].hip.pelvis, fusion["hip_centre"]["motion_sd_m"]),
        "MRI, registered": (mm.hip_centre["R"], mm.hip_centre_sd["R"]),
        "MobileBody + MRI (fused)": (fused.model.legs["R"].hip.pelvis, fusion["hip_centre"]["sd_m"])}
hip_errors = {}
print(f"{'right hip centre':26} {'ΔX':>7} {'ΔY':>7} {'ΔZ':>7} {'|Δ|':>7} {'σ':>6}   (mm, pelvis frame)")
for name, (centre, sd) in hips.items():
    delta = (np.asarray(centre) - true_hip) * 1000
    hip_errors[name] = np.linalg.norm(delta)
    print(f"{name:26} {delta[0]:7.1f} {delta[1]:7.1f} {delta[2]:7.1f} {hip_errors[name]:7.1f} {sd * 1000:6.1f}")

true_length = float(truth["femur_length"])
print(f"\n{'right femur length':26} {'value':>7} {'error':>7} {'σ':>6}   (mm)")
for name, (value, sd) in {"MobileBody (closure)": (fusion["femur_length"]["motion_m"], fusion["femur_length"]["motion_sd_m"]),
                          "MRI": mm.femur_length["R"],
                          "MobileBody + MRI (fused)": (fusion["femur_length"]["fused_m"], fusion["femur_length"]["sd_m"])}.items():
    print(f"{name:26} {value * 1000:7.1f} {(value - true_length) * 1000:7.1f} {sd * 1000:6.1f}")

# %%
fig, ax = plt.subplots(figsize=(7, 3))
ax.barh(list(hip_errors)[::-1], list(hip_errors.values())[::-1], color=["tab:green", "tab:purple", "tab:blue", "0.5"])
for y, value in enumerate(list(hip_errors.values())[::-1]):
    ax.text(value + 0.2, y, f"{value:.1f} mm", va="center", fontsize=8)
ax.set_xlim(0, 1.15 * max(hip_errors.values()))
ax.set_xlabel("3-D error of the right hip centre (mm)")
ax.set_title("synthetic subject 3: hip-centre error against the truth", fontsize=9)
fig.tight_layout()

# %% [markdown]
# On this subject the regression (Davis) hip centre is about 19 mm off. The CTT, which follows the thigh
# markers and is therefore subject to soft-tissue artefact, halves that error. The registered MRI hip centre is
# within a millimetre: the femoral-head fit (0.3 mm off, section 4) and the registration through the
# skin-covered spines. The virtual and static pelvis geometry disagree by about 6 mm, which enters the MRI σ.
# The MRI σ is well below the CTT scatter, so the fusion gives the MRI a weight of about 0.9, and the fused
# centre is within 1.5 mm. The femur length behaves in the same way: the closure estimate is 8 mm too long, and
# the MRI and fused lengths are within a millimetre.
#
# ## 7. Knee angles with and without fusion (cf. Fig. 18)
#
# Right knee flexion, ab/adduction and rotation (Vicon conventions) of the walk: the truth, Plug-in-Gait,
# MobileBody, and MobileBody with the fused hip centre and segment lengths.

# %%
time = session.walk.time
knee = {"truth": np.degrees(np.asarray(session.truth["angle_RKneeAngles"])),
        "Plug-in-Gait": np.degrees(pig.angles["RKneeAngles"]),
        "MobileBody": np.degrees(plain.angles["RKneeAngles"]),
        "MobileBody + MRI": np.degrees(fused.angles["RKneeAngles"])}
styles = {"truth": dict(color="k", lw=2.5, alpha=0.35), "Plug-in-Gait": dict(color="tab:orange", lw=1),
          "MobileBody": dict(color="tab:blue", lw=1.2), "MobileBody + MRI": dict(color="tab:green", lw=1.2, ls="--")}
fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
for c, (ax, label) in enumerate(zip(axes, ("flexion (°)", "ab/adduction (°)", "rotation (°)"))):
    for name, angles in knee.items():
        ax.plot(time, angles[:, c], label=name, **styles[name])
    ax.set_ylabel(label)
axes[0].legend(fontsize=7, ncol=4, loc="lower center", bbox_to_anchor=(0.5, 1.0))
axes[-1].set_xlabel("time (s)")
fig.suptitle("right knee angles, synthetic subject 3", y=1.0)
fig.tight_layout()

# %%
knee_rms = {}
print(f"{'RMS error vs truth (°)':22} {'flexion':>8} {'ab/add':>8} {'rotation':>9}")
for name in ("Plug-in-Gait", "MobileBody", "MobileBody + MRI"):
    knee_rms[name] = np.sqrt(np.nanmean((knee[name] - knee["truth"]) ** 2, axis=0))
    print(f"{name:22} " + " ".join(f"{v:8.2f}" for v in knee_rms[name]))
change = np.abs(knee["MobileBody + MRI"] - knee["MobileBody"]).max(axis=0)
print("largest change from the fusion (°):", " / ".join(f"{v:.3g}" for v in change))
print("peak flexion (°):", ", ".join(f"{name} {angles[:, 0].max():.1f}" for name, angles in knee.items()))
print("RMS of the true ab/adduction and rotation (°):",
      " / ".join(f"{v:.2f}" for v in np.sqrt(np.mean(knee["truth"][:, 1:] ** 2, axis=0))))

# %% [markdown]
# MobileBody's knee is a **revolute** joint about its identified axis. Its ab/adduction and rotation are not
# measured: they come from the coupling prior (linear in flexion, fitted to the walk), which splits the hip's
# offset between the joints. Their RMS errors above are to be read against the last printed line, the RMS of the
# true secondary motion: a model that reported zero would score exactly that.
#
# The fusion changes only what it feeds in: the hip centre, the femur and tibia lengths, and the knee and ankle
# axes (section 9), which turn femur and tibia together about the shank. The first three move the knee
# flexion through the thigh's orientation and through the knee centre, which MobileBody places partly by the
# closed chain (hip centre, femur and tibia lengths, ankle centre); the printed largest change says by how much.
# Over the five subjects of `make report`'s MRI study the flexion RMS error drops by about 0.4° with the fusion;
# on one subject the change can be smaller or larger. The printed peak flexions show where most of the flexion
# error lies, in all three models: the swing peak, against the truth's.
#
# So here the MRI brings a far better hip centre and femur length (section 6), but only a small gain in the knee
# angles. Fixing the model's geometry from the MRI (the idea of the paper's Fig. 18) mainly improves the joint
# centres. It does not give the knee's secondary rotations, which this model does not measure. That takes
# information no single static scan holds: how the knee moves when it flexes.
#
# ## 8. A flexed-knee scan: the knee's coupled secondary motion
#
# A real knee couples ab/adduction and rotation to flexion (the tibia turns internally as the knee flexes). A
# second scan of the same leg with the knee flexed shows that coupling. The phantom's second scan has the knee at
# 40° flexion, in the subject's true coupled pose. `knee_coupling` registers the flexed scan's femur onto the
# extended one, and then its tibia, by trimmed iterative closest points. The tibia's motion relative to the femur
# between the scans, seen in the extended scan's anatomical frames, gives the knee angles at both scans. The
# frames are: femur Z from the condyle centre to the head centre, Y the condyle axis; tibia Z from the ankle centre
# to the condyle centre, Y the tibial plateau's axis. A straight line through the two scans' angles is the
# coupling. The fused model then turns its femur about the knee so that the knee's angles follow that line at the
# chain's flexion. The tibia, which the foot-up chain carries, turns only about its long axis: the model's knee
# axis is the femur's at the walk's median flexion (the medial knee marker's line), and the coupling says how far
# the femur has turned from the tibia there.

# %%
from mobilebody.mri.registration import knee_coupling
from mobilebody.synthetic.mri import KNEE_SCAN_BONES

flexed_phantom = mri_phantom(session, knee_flexion=np.radians(40.0), bones=KNEE_SCAN_BONES)
flexed_surfaces = segment_bones(flexed_phantom.image, flexed_phantom.spacing, flexed_phantom.origin).surfaces
coupling = knee_coupling(seg.surfaces, flexed_surfaces, lm, "R", PHANTOM_ORIENTATION)
print(f"registration RMS: femur {coupling.registration_rms_m['femur'] * 1000:.2f} mm, "
      f"tibia {coupling.registration_rms_m['tibia'] * 1000:.2f} mm")
print(f"{'knee angles (°)':22} {'flexion':>8} {'ab/add':>8} {'rotation':>9}")
for name, measured, true in (("extended scan", coupling.extended, truth["knee_angles"]),
                             ("flexed scan", coupling.flexed, flexed_phantom.landmarks["knee_angles"])):
    print(f"{name + ', MRI':22} " + " ".join(f"{v:8.2f}" for v in np.degrees(measured)))
    print(f"{name + ', truth':22} " + " ".join(f"{v:8.2f}" for v in np.degrees(true)))
c = session.model["coupling"]["R"]
print(f"slopes (° per °): ab/adduction {coupling.slope[0]:+.3f} (truth {c[1]:+.3f}), "
      f"rotation {coupling.slope[1]:+.3f} (truth {c[3]:+.3f})")

mm.knee_coupling["R"] = coupling
coupled = footup_with_mri(session.walk, params, mm, static=session.static, plain=plain)
knee["MobileBody + MRI, flexed scan"] = np.degrees(coupled.angles["RKneeAngles"])

# %%
fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
for c_, (ax, label) in enumerate(zip(axes, ("ab/adduction (°)", "rotation (°)")), start=1):
    for name, style in (("truth", styles["truth"]), ("MobileBody + MRI", styles["MobileBody + MRI"]),
                        ("MobileBody + MRI, flexed scan", dict(color="tab:red", lw=1.2))):
        ax.plot(time, knee[name][:, c_], label=name, **style)
    ax.set_ylabel(label)
axes[0].legend(fontsize=7, ncol=3, loc="lower center", bbox_to_anchor=(0.5, 1.0))
axes[-1].set_xlabel("time (s)")
fig.suptitle("right knee secondary angles with the flexed-knee scan, synthetic subject 3", y=1.0)
fig.tight_layout()

print(f"{'RMS error vs truth (°)':30} {'flexion':>8} {'ab/add':>8} {'rotation':>9}")
for name in ("MobileBody", "MobileBody + MRI", "MobileBody + MRI, flexed scan"):
    knee_rms[name] = np.sqrt(np.nanmean((knee[name] - knee["truth"]) ** 2, axis=0))
    print(f"{name:30} " + " ".join(f"{v:8.2f}" for v in knee_rms[name]))

# %% [markdown]
# The registration leaves 0.1–0.8 mm RMS on the femur and 1.3 mm on the tibia. The tibia is slanted
# through the 4 mm slices of the flexed scan, so its surface is sampled differently in the two scans. The turn
# itself is recovered within 0.1–0.5° (tested against the phantom's truth in `tests/test_mri.py`). The
# ab/adduction at the extended scan comes from the two mechanical axes and is within about 0.2° of the truth.
# The rotation there comes from the plateau axis against the condyle axis and is up to 1.6° off over the five
# subjects of `make report` (1.6° here). The flexion slope of the ab/adduction is about 0.015° per degree too
# flat. Most of that comes from the condyle-axis error (2.2°), which mixes flexion into the ab/adduction, the
# classic cross-talk. With the coupling, the knee's secondary angles follow the truth's shape; the MRI study's
# fusion table gives their RMS errors over its five subjects beside MobileBody's coupling prior alone. Flexion
# changes little: the femur turns about the knee, at the chain's flexion.
#
# ## 9. The knee and ankle axes: tibial torsion
#
# MobileBody's knee and ankle axes are its foot-derived common axis turned about the tibia-marker line
# (KNE–ANK) by two angles, which the walk's medial markers give (section "separate knee and ankle axes" of
# `footup`). Both marker lines carry soft-tissue artefact of a few millimetres over 80–110 mm, so each turn is
# a few degrees off. The MRI sees the same two axes on the bones, the condyle cylinder and the talar trochlea,
# but not where the markers are: without registering femur and tibia, it gives only the angle between them, the
# **tibial torsion**, measured about the same line (`tibial_torsion`). `fuse` takes the markers' two turns
# (σ 3° each) and the MRI's torsion (σ from the two axis fits, at least 1.5° per axis) and solves the three
# measurements by weighted least squares (`fuse_axis_turns`). The MRI's torsion belongs to the scan's knee pose.
# As the knee flexes, the tibia rotates under the femur's condyle axis, so the walk's median pose has another
# torsion. With the flexed-knee scan the coupling carries the torsion over (`torsion_pose_change`); without it,
# the screw-home rotation over the flexion difference (0.2° per degree) widens the MRI's σ.

# %%
from mobilebody.mri.fusion import tibial_torsion
from mobilebody.mri.landmarks import orientation_matrix
from mobilebody.validation.mri_study import axis_turn_errors

M = orientation_matrix(PHANTOM_ORIENTATION)
d_knee, d_ankle = plain.model.legs["R"].d_knee, plain.model.legs["R"].d_ankle
true_torsion = tibial_torsion(M @ truth["RKJC"], M @ truth["knee_axis"], M @ truth["RAJC"], M @ truth["ankle_axis"],
                              d_knee, d_ankle)
for name, result in (("extended scan", fused), ("with the flexed scan", coupled)):
    t = result.model.mri_fusion["per_side"]["R"]["axis_turns"]
    print(f"{name}: MRI torsion {t['mri_torsion_deg']:+.2f}° (truth at the scan {np.degrees(true_torsion):+.2f}°), "
          f"σ {t['mri_torsion_sd_deg']:.2f}°, carried to the walk's median knee flexion "
          f"({t['walk_knee_flexion_deg']:.0f}° against {t['scan_knee_flexion_deg']:.0f}° in the scanner) by "
          f"{t['pose_change_deg']:+.2f}°")
    print(f"   turns knee / ankle: markers {t['motion_deg'][0]:+.2f} / {t['motion_deg'][1]:+.2f}°, fused "
          f"{t['fused_deg'][0]:+.2f} / {t['fused_deg'][1]:+.2f}°")
print(f"\n{'axis turn error (°)':30} {'knee':>6} {'ankle':>6}")
for name, result in (("MobileBody", plain), ("MobileBody + MRI", fused), ("MobileBody + MRI, flexed scan", coupled)):
    print(f"{name:30} " + " ".join(f"{v:+6.2f}" for v in axis_turn_errors(result, session)))

# %% [markdown]
# The errors are the medians over the walk of the turn from the true axis (the femur's Y for the knee, the
# talocrural axis for the ankle) to the model's, about the tibia-marker line. On this subject the markers' knee
# and ankle turns are about 2° off in opposite directions, so their difference, the torsion, is 4° off. The MRI
# torsion is within a few tenths of a degree of the truth at the scan. The fusion takes the difference back and
# shares it between the two turns, and both errors fall. With the flexed scan the torsion is carried to the
# walk's knee pose (about 2° here) and trusted more, and both turns end within half a degree.
#
# Over the five subjects of `make report`'s MRI study the knee and ankle turn errors fall from 1.6° and 2.0° RMS
# to 1.3° and 1.6°, and with the flexed scan to 1.4° and 1.0°. On ten subjects (seeds 0–9, a throw-away sweep)
# they fall from 2.7° and 2.8° to 1.4° and 1.8° (flexed scan: 1.6° and 1.3°). The knee axis is the Y axis of the
# model's femur, tibia and foot, so the segments turn with it: on the ten subjects the tibia orientation error
# falls from 2.8° to 2.5° RMS and the hip rotation from 3.7° to 3.2°. On the report's five, whose marker turns
# were already within 2°, the segment orientations barely change. The knee's own secondary angles do not change
# without the flexed scan, because the knee stays revolute.
#
# ## 10. The MRI bones in the walk
#
# `bone_poses` carries the MRI femur and tibia into the lab with a fitted model: each bone's anatomical frame from
# its landmarks (femur: condyle centre to head centre, condyle axis; tibia: ankle centre to condyle centre,
# plateau axis) is laid onto the model's segment frame at its distal joint centre. Here the segmented bones
# follow the fused model (with the flexed-scan coupling) through one stride, seen from the right, with the true
# joint centres for comparison.

# %%
from mobilebody.mri.registration import bone_poses

poses = bone_poses(lm, coupled, "R", PHANTOM_ORIENTATION)
stride = np.flatnonzero((time >= time[0] + 0.2) & (time <= time[0] + 1.3))
fig, ax = plt.subplots(figsize=(9, 4.5))
for k, frame in enumerate(stride[::22]):
    for bone, colour in (("femur", "tab:blue"), ("tibia", "tab:green")):
        R, t = poses[bone]
        points = seg.surfaces[bone][::15] @ R[frame].T + t[frame]
        ax.plot(points[:, 0], points[:, 2], ".", ms=0.6, color=colour, alpha=0.5)
    for centre in ("RHJC", "RKJC", "RAJC"):
        ax.plot(*session.truth[centre][frame, [0, 2]], "k+", ms=8)
ax.set_aspect("equal")
ax.set_xlabel("lab X, walking direction (m)")
ax.set_ylabel("lab Z (m)")
ax.set_title("segmented femur (blue) and tibia (green) carried by the fused model; true joint centres (+)",
             fontsize=9)
fig.tight_layout()

# %% [markdown]
# Registered onto the true segment frames instead of a model's, the bones land within the landmarks' own errors
# (femoral head 0.3 mm, tibial condyles 1.7 mm off the true joint centres, orientation within 1°; tested in
# `tests/test_mri.py`). With the fused model they carry its errors: the segment orientations are 2–3° off and
# the knee centre a few millimetres.

# %% [markdown]
# ## 11. The chain from a DICOM series: scan → landmarks → model → walk
#
# A scanner delivers a DICOM series, not the phantom's arrays. `write_phantom_dicom` writes the phantom as an
# axial MR series in LPS patient axes with its true geometry. `load_mri_source`, the reader behind
# `mobilebody mri landmarks SOURCE` and `--mri SOURCE`, reads the series back, segments it and extracts the
# landmarks. The same reader takes the .npz that `write_phantom` stores, which holds the image section 2
# segmented; it segments that image as section 2 does, so section 3's landmarks are the .npz route's. The two
# routes are compared in the patient axes (`orientation_matrix`), each against the other and the .npz route
# against the truth.

# %%
import tempfile
from pathlib import Path

from mobilebody.synthetic.mri import write_phantom_dicom

with tempfile.TemporaryDirectory() as folder:
    slices = write_phantom_dicom(phantom, Path(folder) / "dicom")
    dicom = load_mri_source(Path(folder) / "dicom")
print(f"{len(slices)} DICOM slices read back as a {dicom.kind} in {dicom.orientation} axes; segmented: "
      + ", ".join(f"{bone} {len(points)} points" for bone, points in dicom.surfaces.items()))

to_patient = {"npz": orientation_matrix(PHANTOM_ORIENTATION), "dicom": orientation_matrix(dicom.orientation)}
print(f"\n{'landmark':38} {'DICOM − .npz (mm)':>18} {'.npz − truth (mm)':>18}")
for bone, name in (("femur", "femoral_head_centre"), ("femur", "femur_length"), ("foot", "ankle_centre"),
                   ("foot", "hindfoot_contact_circle"), ("foot", "forefoot_medial_contact_circle")):
    npz_value, dicom_value = lm[bone].landmarks[name].value, dicom.landmarks[bone].landmarks[name].value
    if name == "femur_length":
        between, error = float(dicom_value) - float(npz_value), float(npz_value) - truth[name]
    else:
        between = np.linalg.norm(to_patient["dicom"] @ dicom_value - to_patient["npz"] @ npz_value)
        error = np.linalg.norm(npz_value - truth[name])
    print(f"{bone + '.' + name:38} {between * 1000:18.4f} {error * 1000:18.2f}")

# %% [markdown]
# The DICOM route segments the same voxels on permuted axes, so its segmentation finds the bones' surface points
# in another order. Fits that depend on the order of their points move by the amounts in the first column, to be
# set against the landmarks' errors in the second.
#
# **The model.** `mri_model` registers the DICOM landmarks to the static trial as in section 6. Its
# `bone_geometry()` gives the scan's femur (head centre → condyle centre, with the condylar width) and tibia
# (condyle centre → ankle centre), from which the thigh's and shank's mass properties follow (`bone_segment`:
# Dempster's mass fraction, its CoM fraction of the bone's length, its radii of gyration stretched to the
# bone). Beside them are Dempster's values on the lengths the markers give (the plain fit's joint centres), as
# the model has them without a scan, and the true lengths.

# %%
from mobilebody.model.inverse_dynamics import lower_body_from_kinematics

scan_model = mri_model(dicom.landmarks, session.static, params, "R", dicom.orientation)
bones = scan_model.bone_geometry()
body_mass = session.walk.subject["Bodymass"]
segments = {"Dempster, marker lengths": lower_body_from_kinematics(session.walk, plain, body_mass),
            "bone-scaled, DICOM scan": lower_body_from_kinematics(session.walk, plain, body_mass, bones=bones)}
lengths = {"Dempster, marker lengths": (segments["Dempster, marker lengths"].femur_length[1],
                                        segments["Dempster, marker lengths"].tibia_length[1]),
           "bone-scaled, DICOM scan": (bones["R"]["thigh"].length, bones["R"]["shank"].length)}
print(f"true lengths: femur {truth['femur_length'] * 1000:.1f} mm, tibia {truth['tibia_length'] * 1000:.1f} mm; "
      f"the scan's condylar width {bones['R']['thigh'].width * 1000:.1f} mm; body mass {body_mass:.1f} kg")
print(f"\n{'right segment':34} {'length':>7} {'mass':>6} {'CoM':>6} {'I sagittal':>11} {'I frontal':>10} "
      f"{'I long':>8}")
print(f"{'':34} {'(mm)':>7} {'(kg)':>6} {'(mm)':>6} {'(kg·m²)':>11} {'(kg·m²)':>10} {'(kg·m²)':>8}")
for k, segment_name in enumerate(("thigh", "shank")):
    for source, body in segments.items():
        s = getattr(body, segment_name)[1]                      # (left, right)
        print(f"{segment_name + ', ' + source:34} {lengths[source][k] * 1000:7.1f} {s.mass:6.2f} "
              f"{-s.com[2] * 1000:6.1f} {s.inertia[0]:11.4f} {s.inertia[1]:10.4f} {s.inertia[2]:8.4f}")

# %% [markdown]
# Mass stays Dempster's fraction of body mass on both rows: a bone's size says little about the muscle on it.
# The CoM and the moments follow the length each row uses, so the rows differ as far as the markers' joint-centre
# distances differ from the bones'; the thigh's moments also carry the scan's condylar width.
#
# **The foot's prior.** `foot_prior` takes from the foot's landmarks what stays the same in any pose of the scan:
# the triangle ankle centre – heel circle – first metatarsal circle (its three sides), the two circles' radii,
# the heel circle's offset along the ankle axis and the heel → first metatarsal line's angle out of the plane
# normal to that axis, each with its σ (§4.4). Two priors are shown: from the segmented DICOM scan, and from the
# foot's landmarks on the placed bones' surfaces (1 mm samples), which `phantom_foot_stance` returns with its
# stance below.

# %%
from mobilebody.model.foot_spatial import identify_spatial_stance, initial_spatial_foot
from mobilebody.mri.foot import foot_prior
from mobilebody.synthetic.foot import BODY_MASS, phantom_foot_stance

case = phantom_foot_stance(session.seed)
priors = {"DICOM scan": foot_prior(dicom.landmarks["foot"], "R"), "bones' surfaces": foot_prior(case.landmarks, "R")}
print(f"{'prior quantity':24} " + " ".join(f"{name:>22}" for name in priors))
for quantity in priors["bones' surfaces"].quantities:
    cells = []
    for prior in priors.values():
        value, sd = prior.quantities.get(quantity, (np.nan, np.nan))
        scale, unit = (np.degrees(1.0), "°") if quantity.endswith("heading") else (1000.0, "mm")
        cells.append(f"{value * scale:9.2f} ± {sd * scale:5.2f} {unit:2}")
    print(f"{quantity:24} " + " ".join(f"{c:>22}" for c in cells))

# %% [markdown]
# **Eq. 25 on known truth.** `phantom_foot_stance` builds an elastic foot whose heel circle and first-metatarsal
# circle are the phantom bones' circles, stands it flat, loads it with a stance (the COP from the heel to the
# fore foot, a small roll moment), and takes its equilibria with 1 mm / 1° noise as the measured pose. Eq. 25
# (`identify_spatial_stance`) then identifies the foot from that stance with the prior of the bones' surfaces.
# The baseline is the prior alone (`initial_spatial_foot` with `prior.standing(...)`): its triangle standing on
# the static trial's floor; eq. 25 starts from it and from variants of it. The segmented scan's prior is scored
# the same way, alone. Eq. 25 without a prior takes about as long again and is not run here.

# %%
stance = case.stance
standing = {name: initial_spatial_foot(stance, BODY_MASS, prior.standing(stance.sagittal.neutral_height,
                                                                          stance.ankle_axis))
            for name, prior in priors.items()}
fit = identify_spatial_stance(stance, BODY_MASS, priors["bones' surfaces"])
estimates = {"eq. 25 + prior (bones' surfaces)": fit.foot, "prior alone (bones' surfaces)": standing["bones' surfaces"],
             "prior alone (DICOM scan)": standing["DICOM scan"]}
print(f"{'circle centres vs truth':36} {'heel (mm)':>10} {'1st metatarsal (mm)':>20}")
for name, foot in estimates.items():
    heel, medial = case.circle_errors(foot)
    print(f"{name:36} {heel * 1000:10.2f} {medial * 1000:20.2f}")
print(f"eq. 25's pose misfit with the prior: pitch {np.degrees(fit.pose_rms['pitch']):.2f}°, roll "
      f"{np.degrees(fit.pose_rms['roll']):.2f}°, ankle height {fit.pose_rms['ankle_z'] * 1000:.2f} mm RMS "
      f"(the pose's noise: 1° and 1 mm)")

# %% [markdown]
# The first two rows show what the stance adds to the prior of the bones' surfaces; the third row, set against
# the second, shows how far the segmented scan's circles move the prior's triangle. `tests/test_foot_spatial.py`
# holds eq. 25 with the prior to within 3 mm of the truth on subject 3's stance.
#
# **The walk.** The model from the DICOM landmarks, fused with the markers as in section 6, fits the walk. Its
# right knee angles and hip centre are set against section 6's fused fit (the .npz route's landmarks) and the
# truth.

# %%
chain = footup_with_mri(session.walk, params, scan_model, static=session.static, plain=plain)
knee["MobileBody + MRI, DICOM scan"] = np.degrees(chain.angles["RKneeAngles"])
print("largest difference from section 6's fused knee angles (°):", " / ".join(
    f"{v:.3g}" for v in np.abs(knee["MobileBody + MRI, DICOM scan"] - knee["MobileBody + MRI"]).max(axis=0)))
print(f"{'RMS error vs truth (°)':30} {'flexion':>8} {'ab/add':>8} {'rotation':>9}")
for name in ("MobileBody", "MobileBody + MRI", "MobileBody + MRI, DICOM scan"):
    print(f"{name:30} " + " ".join(f"{v:8.2f}" for v in np.sqrt(np.nanmean((knee[name] - knee["truth"]) ** 2,
                                                                          axis=0))))
print(f"right hip centre in the pelvis frame, error: DICOM chain "
      f"{np.linalg.norm(chain.model.legs['R'].hip.pelvis - true_hip) * 1000:.1f} mm, section 6's fused "
      f"{hip_errors['MobileBody + MRI (fused)']:.1f} mm")

# %% [markdown]
# The DICOM series carries the scan through the same reader, segmentation and landmark fits as any other
# source, and the walk's fused kinematics follow from it as from the .npz; the printed differences are what the
# DICOM route's landmark differences above leave in the knee angles and the hip centre.
