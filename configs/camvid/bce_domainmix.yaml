# bce_cutmix.yaml with DomainMix samples.
_base_: [bce_cutmix.yaml, ../parts/domainmix.yaml]
name: camvid-bce-domainmix
