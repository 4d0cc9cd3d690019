# @package _global_
# Blaer & Allen (ICRA 2002): topological localization by R, G, B histograms of masked
# omnidirectional images, raw vs normalised (chromaticity), indoors (12 rooms, stable
# light) and outdoors (8 campus blocks, the light changes between the map and the
# queries, people in view). See experiments/blaer2002.py and papers/blaer2002/README.md.
# Sizes chosen so that the default run takes about a minute on a 2-core CPU.
defaults:
  - /schema/experiment/blaer2002@experiment
  - _self_
experiment:
  name: blaer2002
  # The omni camera: a square image with the mirror circle inside it. The camera body
  # is the inner circle; elevations +elevation_max_deg (at body_radius) to
  # -elevation_min_deg (at the rim) come from a rendered panorama.
  camera:
    image_size: 160            # pixels (the paper: 640 x 480, a mirror circle ~ 450 wide)
    outer_radius: 78.0         # mirror rim, pixels
    body_radius: 10.0          # the camera itself, pixels
    panorama_height: 40        # rendered rows (~ 1.9 degrees each)
    panorama_width: 256        # rendered columns (~ 1.4 degrees each)
    elevation_max_deg: 60.0    # upward view of the mirror (near the centre)
    elevation_min_deg: 15.0    # downward view (at the rim)
    # The robot's fixed superstructure in view: [bearing_deg, width_deg] wedges in the
    # robot frame (CCW from forward): a mast behind the camera and a thin strut.
    superstructure_wedges: [[180.0, 14.0], [70.0, 3.0]]
  bins: 256                    # per band (R, G, B)
  margin: 0.1                  # candidate set: regions within 10 % of the best distance
  render_batch_size: 100       # panoramas per render call (memory)
  feature_batch_size: 64       # omni images histogrammed at a time
  match_batch_size: 50         # queries matched at a time (memory: x references)
  indoor:
    num_regions: 12            # rooms (the paper: 12 regions on one floor)
    regions_per_row: 4
    references_per_region: 30
    queries_per_region: 20
    clearance: 0.35            # metres from walls and furniture
    noise_std: 0.01            # camera noise, references and queries alike
    inner_mask_elevation_deg: 60.0   # the inner circle covers the camera only
    # Wall colours: 3 shared hues for the 12 rooms (an office floor painted from a small
    # palette). null: every room its own hue.
    wall_hues: 3
    # Rooms of one hue decorated alike (one wall shade and wallpaper, one furniture
    # colour, one picture): they differ only by layout, like the paper's look-alike
    # corner rooms. With false (each wall, box and picture drawn on its own) every room
    # is distinctive and both features reach 100 %, so the indoor comparison says nothing.
    uniform_decor: true
  outdoor:
    num_regions: 8             # campus blocks (the paper: 8 regions)
    regions_per_row: 4
    references_per_region: 120 # the paper: ~120 images per region
    queries_per_region: 50     # 400 queries (the paper tested 400)
    clearance: 1.0
    noise_std: 0.01
    # Sky above this elevation is masked with an enlarged inner circle (the paper's
    # compromise between hiding the sky and keeping the building tops).
    inner_mask_elevation_deg: 35.0
    # Between the map and the queries: the sun moves (hours later; other facades lit),
    # and each query gets exposure gain 2^U(-s, s), colour cast exp(0.3 s U(-1, 1)) per
    # channel (no change of brightness) and num_shadows shadows darkening 0.6 s U(0.5, 1)
    # (jaxloc.sim.sample_lighting with strength s)...
    sun_shift_deg: 90.0
    lighting_strength: 1.0
    num_shadows: 2
    # ... and with probability people_rate, people hide U(people_fraction) of the bearings.
    people_rate: 0.5
    people_fraction: [0.05, 0.2]
  # Outdoors, also match the same queries with parts of the change switched off (no
  # change / sun moved / sun + lighting / + people), L1 only: which part costs what.
  ablation: true
  # Outdoors, also the full change at these other lighting strengths (L1; sensitivity).
  strength_sweep: [0.25, 0.5, 1.5]
