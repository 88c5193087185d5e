# The paper's Table I / Fig. 5 on CamVid (issue 5): every method of configs/camvid/, trained
# on CamVid train with ../shared/data/ood-images (its training part) as the OoD dataset, then
#   task a (OoD detection): CamVid test with pasted COCO objects (non-driving categories of
#     coco-tiny val2017) and, second, with shape cut-outs of the *held-out* OoD images (the
#     validation sets cut from one half of them, the test sets from the other); third,
#     "mixed": half the pasted shapes are cut from other CamVid frames (in-distribution);
#   task b (selective segmentation): clean CamVid test, mIoU against coverage;
#   under shift: task b on the shifted pool (per corruption family too) and on its hardest
#     quarter for the baseline (the paper's WildDash protocol), and the COCO task on shifted frames.
# Operating points come from validation sets built the same way from CamVid val (COCO
# train2017 objects, other seeds), never from the test sets.
#   selseg experiment experiments/camvid_table1.yaml                 # CPU schedule (~15 min a row here)
#   selseg experiment experiments/camvid_table1.yaml --schedule gpu  # full resolution, for a GPU
name: camvid-table1
out: runs/experiments/camvid-table1
in_dist: {root: ../shared/data/camvid, class_table: camvid}
resize: [180, 240]  # evaluation size (the CPU schedule's training size)
bootstrap: 1000
# SegmentMeIfYouCan size filters: the ObstacleTrack's 50 / 10 pixels, unscaled (its AnomalyTrack
# uses 500 / 100 at about 2 MPixel; scaled to our 180 x 240 = 0.04 MPixel frames that would be
# about 10 / 2, so ours drop more small blobs than the benchmark would)
component_sizes: [50, 10]
test_sets:
  val-coco:
    split: val
    coco: {annotations: ../shared/data/coco-tiny/annotations/instances_train2017.json, images: ../shared/data/coco-tiny/train2017}
    seed: 1
  test-coco:
    split: test
    coco: {annotations: ../shared/data/coco-tiny/annotations/instances_val2017.json, images: ../shared/data/coco-tiny/val2017}
    seed: 0
  # unlike any training paste (issue 15: our pastes should not be the only judge): soft-edged
  # COCO objects (opacity = the mask blurred with sigma 2 px at CamVid's 360x480, so about 1 px
  # at the 180x240 evaluation size; labels at its half level) over a wider range of sizes (6-60%
  # of the frame height against 15-40%)
  val-coco-soft:
    split: val
    coco: {annotations: ../shared/data/coco-tiny/annotations/instances_train2017.json, images: ../shared/data/coco-tiny/train2017}
    seed: 21
    height: [0.06, 0.6]
    feather: 2.0
  test-coco-soft:
    split: test
    coco: {annotations: ../shared/data/coco-tiny/annotations/instances_val2017.json, images: ../shared/data/coco-tiny/val2017}
    seed: 20
    height: [0.06, 0.6]
    feather: 2.0
  val-shapes: {split: val, shapes: {root: ../shared/data/ood-images, part: holdout, half: 0}, seed: 1}
  test-shapes: {split: test, shapes: {root: ../shared/data/ood-images, part: holdout, half: 1}, seed: 0}
  # seam control: as many pasted shapes cut from other CamVid frames (labelled with their
  # classes, in-distribution) as from held-out OoD images; a detector of paste seams flags both
  val-mixed: {split: val, shapes: {root: ../shared/data/ood-images, part: holdout, half: 0}, seed: 11, objects: [2, 3], in_dist_pastes: 0.5}
  test-mixed: {split: test, shapes: {root: ../shared/data/ood-images, part: holdout, half: 1}, seed: 10, objects: [2, 3], in_dist_pastes: 0.5}
  val-clean: {images: ../shared/data/camvid/val, labels: ../shared/data/camvid/valannot, ignore_id: 11}
  test-clean: {images: ../shared/data/camvid/test, labels: ../shared/data/camvid/testannot, ignore_id: 11}
  # under distribution shift: the frames under selseg.evaluation.corruptions (ImageNet-C's noise, blur,
  # weather and digital corruptions and the colour shifts; 17 corruptions x severities 1-5), four
  # (corruption, severity) pairs per frame dealt evenly over the 85, corrupted at the evaluation size
  val-shifted: {source: val-clean, shift: {copies: 4, seed: 1}}
  test-shifted: {source: test-clean, shift: {copies: 4, seed: 0}}
  # the paper's protocol (WildDash's 1000 hardest of ~4300 for the baseline): the quarter of each
  # pool the baseline's first seed segments worst by mIoU
  val-shifted-hardest: {source: val-shifted, hardest: {row: baseline, count: 101}}
  test-shifted-hardest: {source: test-shifted, hardest: {row: baseline, count: 233}}
  # the OoD task under shift: the COCO pastes, then the whole frame corrupted (one pair per frame)
  val-coco-shifted: {source: val-coco, shift: {copies: 1, seed: 3}}
  test-coco-shifted: {source: test-coco, shift: {copies: 1, seed: 2}}
  # real shift with real labels (issue 33): IDD Lite (Indian roads, another camera) in its 7 level-1
  # classes; the networks never train on it. Only its train split is at hand (1403 frames in 309
  # sequences): divided by sequence into a fixed validation part (526 frames of 106 sequences: thresholds and every
  # choice) and a disjoint test part (877 frames), selseg.data.labelled.part_of; 320x227 frames
  # evaluated at the experiment's size (a 6% vertical stretch to CamVid's 4:3). No OoD labels: the
  # OoD task is not defined on it, only the coverage task, through the class map camvid:idd_level1
  val-idd: {split: train, dataset: {format: idd_lite, root: ../shared/data/idd-lite}, part: val, objects: [0, 0]}
  test-idd: {split: train, dataset: {format: idd_lite, root: ../shared/data/idd-lite}, part: test, objects: [0, 0]}
  # the paper's protocol on it: the quarter of each part the baseline's first seed segments worst
  val-idd-hardest: {source: val-idd, hardest: {row: baseline, count: 131, label_map: "camvid:idd_level1"}}
  test-idd-hardest: {source: test-idd, hardest: {row: baseline, count: 219, label_map: "camvid:idd_level1"}}
tasks:
  coco: {test: test-coco, calibrate: val-coco, kind: ood}
  shapes: {test: test-shapes, calibrate: val-shapes, kind: ood}
  coco-soft: {test: test-coco-soft, calibrate: val-coco-soft, kind: ood}
  mixed: {test: test-mixed, calibrate: val-mixed, kind: ood}
  coverage: {test: test-clean, calibrate: val-clean, kind: coverage}
  coverage-shifted: {test: test-shifted, calibrate: val-shifted, kind: coverage, group_by: family}
  coverage-hardest: {test: test-shifted-hardest, calibrate: val-shifted-hardest, kind: coverage}
  coco-shifted: {test: test-coco-shifted, calibrate: val-coco-shifted, kind: ood}
  coverage-idd: {test: test-idd, calibrate: val-idd, kind: coverage, label_map: "camvid:idd_level1"}
  coverage-idd-hardest: {test: test-idd-hardest, calibrate: val-idd-hardest, kind: coverage, label_map: "camvid:idd_level1"}
schedules:
  # the paper's encoder, from scratch (no ResNet-18 ImageNet weights load offline): every table of
  # docs/notebook.md before the ImageNet section; pinned here, since the shipped configs now
  # start from the ImageNet EfficientNet-Lite0
  cpu:
    set: [model.backbone=resnet18, model.pretrained=false, model.output_stride=8]
  # the same rows from the ImageNet EfficientNet-Lite0 at output stride 8 (the shipped configs'
  # encoder, chosen in docs/performance.md), same schedule; out: runs/experiments/camvid-table1-cpu-imagenet
  cpu-imagenet:
    set: [model.backbone=tf_efficientnet_lite0, model.pretrained=true, model.output_stride=8]
  # issue 15's best baseline recipe on the CPU (docs/performance.md, "Encoders": test mIoU 0.550
  # for the baseline config, two seeds): the ImageNet encoder on 360x480 frames with DeepLab's
  # scale jitter, lr 2e-3, twice the steps (1200 stage-1 steps of batch 8, 128x128 crops),
  # evaluated at 360x480; defined 2026-12-17; only the baseline has run on it (docs/notebook.md)
  cpu-imagenet-long:
    set: [model.backbone=tf_efficientnet_lite0, model.pretrained=true, model.output_stride=8,
          "data.resize=[360,480]", "data.random_scale=[0.5,1.5]", stages.stage1.lr=2e-3]
    step_factor: 2
    resize: [360, 480]
    component_sizes: [200, 40]  # ObstacleTrack's 50 / 10 scaled by the 4x pixel count
  # 360x480 frames, 352x352 crops, bf16, 20x the steps (12000 stage-1 steps of batch 8)
  gpu:
    set: ["data.resize=[360,480]", "data.crop_size=[352,352]", data.num_workers=8, trainer.accelerator=gpu,
          trainer.precision=bf16-mixed, model.channels_last=true, loss.max_vectors=null]
    step_factor: 20
    resize: [360, 480]
    component_sizes: [200, 40]  # ObstacleTrack's 50 / 10 scaled by the 4x pixel count
rows:
  # the paper's Table I (rows run in this order: the paper's system and the baseline first);
  # two seeds for the three best rows of task a, for the best of task b (baseline, kl-cutmix) and
  # for the ablations' reference, oodcon-domainmix
  - {name: baseline, config: configs/camvid/baseline.yaml, score: max_softmax, seeds: [0, 1]}
  - {name: oodcon-domainmix, config: configs/camvid/oodcon_domainmix.yaml, score: ood_decoder, seeds: [0, 1]}
  - {name: oodcon-cutmix, config: configs/camvid/oodcon_cutmix.yaml, score: ood_decoder, seeds: [0, 1]}
  - {name: bce-domainmix, config: configs/camvid/bce_domainmix.yaml, score: ood_decoder}
  - {name: bce-cutmix, config: configs/camvid/bce_cutmix.yaml, score: ood_decoder, seeds: [0, 1]}
  - {name: kl-domainmix, config: configs/camvid/kl_domainmix.yaml, score: max_softmax}
  - {name: kl-cutmix, config: configs/camvid/kl_cutmix.yaml, score: max_softmax, seeds: [0, 1]}
  # beyond the paper: the OoD decoder combined with the segmenter's confidence (no new training)
  - {name: oodcon-domainmix+combined, scores_of: oodcon-domainmix, score: combined}
  - {name: oodcon-cutmix+combined, scores_of: oodcon-cutmix, score: combined}
  # beyond the paper: the field's post-hoc scores of the baseline's segmenter (no new training),
  # free energy (Liu et al., NeurIPS 2020) and MaxLogit (Hendrycks et al., ICML 2022); every
  # evaluation already computes them beside the row's own score, these rows put them in the tables
  - {name: baseline+energy, scores_of: baseline, score: energy}
  - {name: baseline+max-logit, scores_of: baseline, score: max_logit}
  # ours, for the coverage task under shift (issue 16): the baseline's max-softmax weighted by the
  # frame's mean max-softmax, so that one threshold rejects more of the frames the segmenter is
  # unsure of throughout (selseg.evaluation.scores.frame_max_softmax_score; no new training)
  - {name: baseline+frame, scores_of: baseline, score: frame_max_softmax}
  # ours, for the coverage task: stage 2 also learns where the frozen segmenter is wrong (failure
  # prediction on the OoD decoder; configs/camvid/*_failure.yaml); stage 1 is the named row's, reused
  - {name: oodcon-domainmix-failure, config: configs/camvid/oodcon_domainmix_failure.yaml, score: ood_decoder, stages_of: {stage1: oodcon-domainmix}, seeds: [0, 1]}
  - {name: oodcon-cutmix-failure, config: configs/camvid/oodcon_cutmix_failure.yaml, score: ood_decoder, stages_of: {stage1: oodcon-cutmix}, seeds: [0, 1]}
  - {name: oodcon-domainmix-failure+combined, scores_of: oodcon-domainmix-failure, score: combined}
  - {name: oodcon-cutmix-failure+combined, scores_of: oodcon-cutmix-failure, score: combined}
  # the failure stage 2 on frames corrupted by ImageNet-C's validation corruptions (none of them in
  # a test set), so that the frozen segmenter makes mistakes to learn from
  - {name: oodcon-cutmix-failure-corrupted, config: configs/camvid/oodcon_cutmix_failure_corrupted.yaml, score: ood_decoder, stages_of: {stage1: oodcon-cutmix}, seeds: [0, 1]}
  - {name: oodcon-cutmix-failure-corrupted+combined, scores_of: oodcon-cutmix-failure-corrupted, score: combined}
  # ours, for the coverage task: each score ranked within its predicted class by the validation
  # set's per-class CDFs (selseg.evaluation.classwise; no new training), so that one threshold
  # rejects about the same share of every class instead of the rare classes whole (from scratch:
  # no coverage gain, more pixel risk; docs/notebook.md)
  - {name: baseline+classwise, scores_of: baseline, score: max_softmax_classwise}
  - {name: oodcon-cutmix+combined-classwise, scores_of: oodcon-cutmix, score: combined_classwise}
  - {name: oodcon-cutmix-failure+classwise, scores_of: oodcon-cutmix-failure, score: ood_decoder_classwise}
  - {name: oodcon-cutmix-failure+combined-classwise, scores_of: oodcon-cutmix-failure, score: combined_classwise}
  # issue 34: a row's two seeds as one network (mean probabilities; no new training), evaluated in
  # OUT/ROW/ensemble: the ensemble's mean max-softmax, predictive entropy, mutual information (the
  # expected KL of the members to their mean) and the members' mean OoD decoder
  - {name: baseline-ensemble, ensemble_of: baseline, score: max_softmax, seeds: [0, 1]}
  - {name: baseline-ensemble+entropy, scores_of: baseline-ensemble, score: entropy}
  - {name: baseline-ensemble+mi, scores_of: baseline-ensemble, score: mutual_information}
  - {name: oodcon-domainmix-ensemble, ensemble_of: oodcon-domainmix, score: ood_decoder, seeds: [0, 1]}
  - {name: oodcon-domainmix-ensemble+max-softmax, scores_of: oodcon-domainmix-ensemble, score: max_softmax}
  # issue 34: test-time augmentation of each seed (no new training), evaluated in OUT/ROW/seedS:
  # the mean probabilities of the frame and its mirror; scores as an ensemble's (mutual
  # information: the two views' disagreement)
  - {name: baseline-tta-flip, tta_of: baseline, tta: {flip: true}, score: max_softmax, seeds: [0, 1]}
  - {name: baseline-tta-flip+entropy, scores_of: baseline-tta-flip, score: entropy}
  - {name: baseline-tta-flip+mi, scores_of: baseline-tta-flip, score: mutual_information}
  # and at three scales (0.75, 1, 1.25 of the evaluation size, each with its mirror: 6 views,
  # resized back to the frame before averaging)
  - {name: baseline-tta-flip-scales, tta_of: baseline, tta: {flip: true, scales: [0.75, 1.0, 1.25]}, score: max_softmax, seeds: [0, 1]}
  - {name: baseline-tta-flip-scales+entropy, scores_of: baseline-tta-flip-scales, score: entropy}
  # issue 39: the fast deployed network, oodcon-cutmix's recipe at output stride 16 with DeepLabV3+'s
  # skip from the encoder's stride-4 features (model.seg_decoder=deeplabv3plus; docs/performance.md)
  - {name: oodcon-cutmix-os16-skip, config: configs/camvid/oodcon_cutmix.yaml, score: ood_decoder,
     set: [model.output_stride=16, model.seg_decoder=deeplabv3plus]}
  # and the OoD decoder at stride 4 too (model.ood_decoder_skip): the stride-16 grid smeared the
  # pasted objects' borders (COCO AUROC 0.930 against oodcon-cutmix's 0.963)
  - {name: oodcon-cutmix-os16-skip-ood, config: configs/camvid/oodcon_cutmix.yaml, score: ood_decoder,
     set: [model.output_stride=16, model.seg_decoder=deeplabv3plus, model.ood_decoder_skip=true]}
  # ablations of OoDCon + DomainMix
  - {name: abl-r0, config: configs/camvid/oodcon_domainmix.yaml, set: [loss.rejection_ratio=0.0], group: ablation}
  - {name: abl-supcon, config: configs/camvid/oodcon_domainmix.yaml, set: [stages.stage1.losses.oodcon=0.0, stages.stage1.losses.supcon=1.0], group: ablation}
  - {name: abl-r0.1, config: configs/camvid/oodcon_domainmix.yaml, set: [loss.rejection_ratio=0.1], group: ablation}
  - {name: abl-r0.4, config: configs/camvid/oodcon_domainmix.yaml, set: [loss.rejection_ratio=0.4], group: ablation}
  - {name: abl-no-ood-background, config: configs/camvid/oodcon_domainmix.yaml, set: [augmentation.ood_background_probability=0.0], group: ablation, seeds: [0, 1]}
  - {name: abl-no-same-dataset, config: configs/camvid/oodcon_domainmix.yaml, set: [augmentation.same_dataset_probability=0.0], group: ablation}
  - {name: abl-no-blend, config: configs/camvid/oodcon_domainmix.yaml, set: ["augmentation.blend_sigma=[0.0,0.0]"], group: ablation}
  - {name: abl-no-hue-value, config: configs/camvid/oodcon_domainmix.yaml, set: [augmentation.match_hue_value=false], group: ablation}
  - {name: abl-no-jitter, config: configs/camvid/oodcon_domainmix.yaml, set: ["augmentation.jitter=[0.0,0.0,0.0,0.0]"], group: ablation}
  # not a part of DomainMix but a confound: our DomainMix pastes 1-3 crops of 2-20% of the frame
  # (a quarter of them from the same dataset), CutMix 1-2 crops of 5-30%; this row gives
  # DomainMix CutMix's crop count and sizes
  - {name: abl-cutmix-geometry, config: configs/camvid/oodcon_domainmix.yaml, set: [augmentation.max_crops=2, "augmentation.crop_area=[0.05,0.3]"], group: ablation}
  # diagnosis, not a part: DomainMix reduced to CutMix's pastes (OoD crops into driving frames only,
  # CutMix's count and sizes) keeping only its appearance parts (Gaussian blend, hue/value matching,
  # colour jitter); against oodcon-cutmix it measures what the appearance parts cost together
  - {name: abl-appearance-only, config: configs/camvid/oodcon_domainmix.yaml, set: [augmentation.ood_background_probability=0.0, augmentation.same_dataset_probability=0.0, augmentation.max_crops=2, "augmentation.crop_area=[0.05,0.3]"], group: ablation, seeds: [0, 1]}
  # ours, not the paper's: hue means weighted by chroma, value matched by a gamma curve (no
  # clipping); see docs/augmentation.md. One change against oodcon-domainmix, judged on the
  # validation sets first
  - {name: oodcon-domainmix-chroma-gamma, config: configs/camvid/oodcon_domainmix.yaml, set: [augmentation.hue_value_method=chroma_gamma], group: ablation}
