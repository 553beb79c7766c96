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
# # Knee angles: Plug-in-Gait vs MobileBody (paper Fig. 18)
#
# On a synthetic subject (where the bone truth is known) and on a real Vicon walk (btk set A), knee flexion,
# ab/adduction and rotation over the gait cycle. The study code is `mobilebody.validation.studies`.

# %%
import numpy as np

from mobilebody.validation.studies import bundled_cases, knee_angle_study, synthetic_cases

cases = synthetic_cases(seeds=(4,), strides=6) + bundled_cases()[:1]
study = knee_angle_study(cases)
for line in study.headline:
    print(line)

# %%
study.figures["knee_synthetic_4"]

# %%
study.figures["knee_btk_set_A"]

# %% [markdown]
# On the synthetic subject MobileBody's knee — the femur aimed at the fused hip centre, the secondary angles split
# by the coupling prior — has far smaller ab/adduction and rotation errors than Plug-in-Gait's, and beats the
# constant baseline (the truth's own spread: what outputting a constant scores); on the real walk its ab/adduction
# range is smaller (no spurious cross-talk).

# %%
synthetic = study.metrics["synthetic 4"]
pig = np.array(synthetic["Plug-in-Gait"]["L_rms_error_deg"])
ours = np.array(synthetic["MobileBody"]["L_rms_error_deg"])
constant = np.array(synthetic["constant"]["L_rms_error_deg"])
print("left knee RMS error (flex / add / rot), deg")
for name, row in (("Plug-in-Gait", pig), ("MobileBody", ours), ("constant", constant)):
    print(f"  {name:13s}", " / ".join(f"{v:5.2f}" for v in row))
assert ours[1] < pig[1] and ours[2] < pig[2]
assert ours[2] < constant[2]
real = study.metrics["btk set A"]
assert real["MobileBody"]["L_cycle_range_deg"][1] < real["Plug-in-Gait"]["L_cycle_range_deg"][1]

# %% [markdown]
# The whole table, every output of both models beside the constant, on ten subjects none of the model's constants
# was chosen on (`python -m mobilebody.validation.accuracy FIRST STOP` for any other seeds):

# %%
from mobilebody.validation.accuracy import model_accuracy

table = model_accuracy(range(20, 30))
print("\n".join(table.lines()))
