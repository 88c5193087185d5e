# The paper's system: OoDCon (stage 1) + BCE OoD decoder (stage 2), trained on DomainMix
# samples. Same short CPU schedule as oodcon_cutmix.yaml (which uses CutMix-style pastes).
_base_: [oodcon_cutmix.yaml, ../parts/domainmix.yaml]
name: camvid-oodcon-domainmix
