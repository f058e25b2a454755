# The phones of 16 kHz mono s16le speech on stdin, by pocketsphinx's allphone search with
# the model in its wheel: one "start<TAB>end<TAB>PHONE" line each on stdout, in seconds.
# Context-independent phones, lw 2.0, wide beams: the settings that agreed best with
# Festival's own phones, at a fraction of real time.
import sys
from pocketsphinx import Decoder, get_model_path

raw = sys.stdin.buffer.read()
if not raw:
    sys.exit(0)
decoder = Decoder(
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
decoder.start_utt()
decoder.process_raw(raw, full_utt=True)
decoder.end_utt()
frate = decoder.config["frate"]
lines = [
    f"{s.start_frame / frate:.3f}\t{(s.end_frame + 1) / frate:.3f}\t{s.word}\n"
    for s in decoder.seg()
]
sys.stdout.write("".join(lines))
