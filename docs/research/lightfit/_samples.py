"""The samples and chart a pipeline run would hand the light fit (shared by the scripts here)."""
import pocketrefl.pipeline as PL


def samples_and_chart(cap):
    """Run the pipeline on the capture folder ``cap`` up to the light fit; (samples, chart)."""
    saved = {}

    def setup(samples, chart, progress):
        saved.update(samples=samples, chart=chart)
        raise SystemExit

    orig, PL.locality_setup = PL.locality_setup, setup
    try:
        PL.reconstruct(cap, None, resolution=(64, 64), progress=False, references="local",
                       clipped="bound")
    except SystemExit:
        pass
    finally:
        PL.locality_setup = orig
    return saved["samples"], saved["chart"]
