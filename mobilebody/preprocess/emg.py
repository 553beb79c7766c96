"""Surface EMG: linear envelopes and on/off states, for comparing with model activations.

The envelope is the usual one of gait laboratories: a zero-lag band-pass over the surface-EMG band (20–450 Hz,
SENIAM), full-wave rectification and a zero-lag low-pass at 6 Hz.  A muscle is "on" while its envelope exceeds a
fraction of its own peak over the analysed span; the same rule applied to a model's activation makes the two
comparable without calibrating EMG amplitudes.
"""

from __future__ import annotations

import re

import numpy as np
import scipy.signal

from .butterworth import lowpass

__all__ = ["EMG_BAND", "ENVELOPE_CUTOFF", "ON_FRACTION", "emg_envelope", "on_states", "emg_muscle",
           "EMG_MUSCLES"]

EMG_BAND = (20.0, 450.0)
ENVELOPE_CUTOFF = 6.0
#: on while above this fraction of the span's peak
ON_FRACTION = 0.25

#: common electrode abbreviations -> the Gait2392 muscle under the electrode (without the side suffix)
EMG_MUSCLES = {
    "RF": "rect_fem", "RECTFEM": "rect_fem", "VL": "vas_lat", "VASLAT": "vas_lat", "VM": "vas_med",
    "VASMED": "vas_med", "ST": "semiten", "SEMITEN": "semiten", "SM": "semimem", "BF": "bifemlh",
    "BFLH": "bifemlh", "TA": "tib_ant", "TIBANT": "tib_ant", "GL": "lat_gas", "LG": "lat_gas", "GASLAT": "lat_gas",
    "MG": "med_gas", "GASMED": "med_gas", "SOL": "soleus", "PE": "per_long", "PL": "per_long", "PERLONG": "per_long",
    "GMAX": "glut_max2", "GMED": "glut_med2", "ADD": "add_long",
}


def emg_muscle(label: str) -> tuple[str, str] | None:
    """The side ("l"/"r") and Gait2392 muscle of an EMG channel label such as ``R_RF``, ``LTA``, ``R RF``,
    ``RF_R`` or ``Right TA``; None for labels that name no known muscle."""
    text = re.sub(r"[^A-Z]", " ", label.upper()).split()
    if not text:
        return None
    words = [w for w in text if w not in ("EMG",)]
    joined = "".join(words)
    for side_word, side in (("RIGHT", "r"), ("LEFT", "l")):
        if words and words[0] == side_word:
            rest = "".join(words[1:])
            return (side, EMG_MUSCLES[rest]) if rest in EMG_MUSCLES else None
    if len(words) >= 2 and words[0] in ("R", "L") and "".join(words[1:]) in EMG_MUSCLES:
        return words[0].lower(), EMG_MUSCLES["".join(words[1:])]
    if len(words) >= 2 and words[-1] in ("R", "L") and "".join(words[:-1]) in EMG_MUSCLES:
        return words[-1].lower(), EMG_MUSCLES["".join(words[:-1])]
    if joined[:1] in ("R", "L") and joined[1:] in EMG_MUSCLES:
        return joined[0].lower(), EMG_MUSCLES[joined[1:]]
    return None


def emg_envelope(signal: np.ndarray, rate: float) -> np.ndarray:
    """Linear envelopes (Ta, C) of raw EMG channels (Ta, C) sampled at ``rate`` Hz."""
    signal = np.asarray(signal, float)
    if signal.shape[0] < 64:
        raise ValueError(f"{signal.shape[0]} EMG samples are too few for an envelope")
    high = min(EMG_BAND[1], 0.45 * rate)
    b, a = scipy.signal.butter(2, [EMG_BAND[0], high], btype="band", fs=rate)
    band = scipy.signal.filtfilt(b, a, signal - np.mean(signal, axis=0), axis=0)
    return lowpass(np.abs(band), rate, ENVELOPE_CUTOFF)


def on_states(values: np.ndarray, fraction: float = ON_FRACTION) -> np.ndarray:
    """(T, C) bool: each column above ``fraction`` of its own peak."""
    values = np.asarray(values, float)
    peak = np.max(values, axis=0, keepdims=True)
    return values > fraction * np.where(peak > 0, peak, np.inf)
