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
# # Tibia fluctuation (paper Figs. 19–20)
#
# The paper's tibia device carries two markers on a rigid bow on the tibial crest (TIBM1, TIBM2) and one on the
# skin above the crest near the foot (TIBM3). Expressed in a tibia frame, markers close to the bone should
# hardly move; the study measures their average fluctuation in the device frame, the Plug-in-Gait tibia frame
# and the MobileBody tibia frame (and, on synthetic subjects, in the true bone frame).

# %%
from mobilebody.validation.studies import synthetic_cases, tibia_fluctuation_study

study = tibia_fluctuation_study(synthetic_cases(seeds=(1,), strides=6))
print(study.headline[0])
study.figures["tibia_synthetic_1"]

# %%
means = study.metrics["mean_fluctuation_mm"]
print(means)
assert means["MobileBody tibia"] < means["Plug-in-Gait tibia"]
