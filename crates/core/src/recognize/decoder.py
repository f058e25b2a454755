# pocketsphinx's allphone search with the model in its wheel: context-independent phones,
# lw 2.0, wide beams, the settings that agreed best with Festival's own phones, at a
# fraction of real time. Both recognizer scripts (allphone.py, stream.py) follow this.
import sys
from pocketsphinx import Decoder, get_model_path


def allphone_decoder():
    return Decoder(
        hmm=get_model_path("en-us/en-us"),
        allphone=get_model_path("en-us/en-us-phone.lm.bin"),
        lm=None,
        dict=None,
        backtrace=True,
        beam=1e-20,
        pbeam=1e-20,
        lw=2.0,
        loglevel="FATAL",
    )
