"""Phone inventory, engine maps and frame labels."""

from __future__ import annotations

import numpy as np
import pytest

from memorytalker.errors import MemoryTalkerError
from memorytalker.phonetics import phones as P


def test_inventory_is_stable():
    assert P.PHONES[0] == "sil"
    assert len(P.PHONES) == 40 and len(set(P.PHONES)) == 40
    # the 39 CMU phones, lower case
    cmu = ("aa ae ah ao aw ay b ch d dh eh er ey f g hh ih iy jh k l m n ng ow oy p r s sh t th "
           "uh uw v w y z zh").split()
    assert sorted(P.PHONES[1:]) == sorted(cmu)
    assert P.PHONE_INDEX["m"] == P.PHONES.index("m")


def test_every_map_value_is_in_inventory():
    for table in (P.ESPEAK_MAP, P.ARPABET_MAP):
        for sym, mapped in table.items():
            assert all(p in P.PHONE_INDEX for p in mapped), sym


def test_arpabet_strips_stress_and_maps_reductions():
    assert P.map_symbol("AH0", "flite") == ("ah",)
    assert P.map_symbol("ax", "flite") == ("ah",)
    assert P.map_symbol("pau", "flite") == ("sil",)
    assert P.map_symbol("IY1", "arpabet") == ("iy",)
    # espeak 'a' is /ae/; ARPAbet 'aa' is /aa/: separate tables
    assert P.map_symbol("a", "espeak") == ("ae",)
    assert P.map_symbol("aa", "flite") == ("aa",)
    with pytest.raises(MemoryTalkerError, match="not in the phone map"):
        P.map_symbol("QQ", "espeak")


def test_map_phones_splits_absorbs_and_merges():
    raw = [("_:", 0.0, 0.1), ("_", 0.1, 0.2), ("a", 0.2, 0.3), (";", 0.3, 0.35),
           ("@L", 0.35, 0.55), ("m", 0.55, 0.6), ("b", 0.6, 0.6)]
    out = P.map_phones(raw, "espeak")
    assert out[0] == ("sil", 0.0, 0.2)                          # merged pauses
    assert out[1] == ("ae", 0.2, 0.35)                          # ';' absorbed
    assert out[2][0] == "ah" and out[3][0] == "l"               # '@L' split equally
    assert out[2][2] == pytest.approx(0.45) and out[3][1] == pytest.approx(0.45)
    assert out[-1] == ("m", 0.55, 0.6)                          # zero-length dropped


def test_frame_phone_labels_hand_computed():
    # 30 fps: centres 1/60, 3/60, 5/60, ... = 0.0167, 0.05, 0.0833, 0.1167, 0.15, 0.1833
    phones = [("m", 0.0, 0.06), ("aa", 0.06, 0.12), ("p", 0.17, 0.2)]
    labels = P.frame_phone_labels(phones, 7, fps=30.0)
    i = P.PHONE_INDEX
    assert labels.dtype == np.int64 and labels.shape == (7,)
    assert labels.tolist() == [i["m"], i["m"], i["aa"], i["aa"], i["sil"], i["p"], i["sil"]]
    # indices are accepted as well as names; 25 fps grid: centres 0.02, 0.06, 0.10
    labels25 = P.frame_phone_labels([(i["aa"], 0.0, 0.05)], 3, fps=25.0)
    assert labels25.tolist() == [i["aa"], 0, 0]


def test_phone_index_errors():
    with pytest.raises(MemoryTalkerError):
        P.phone_index("xx")
    with pytest.raises(MemoryTalkerError):
        P.phone_index(40)
