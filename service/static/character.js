// A motion made on an uploaded rig (POST /v1/rigs, then rig_id) played on the user's own character. The
// motion's GLB holds, under each person's node (person_1, ...), the rig's joints by their own names and one
// animation; a person's tracks are renamed to the character's nodes of the same names (three.js makes
// repeated names unique in the motion, and keeps the file's own in userData.name), and the root's
// translation is brought into the character's units (a Mixamo export scales its armature by 0.01).
import * as THREE from "three";

export function characterClip(motionGltf, personName, figure) {
  const person = motionGltf.scene.getObjectByName(personName);
  const names = new Map(); // the motion's node name -> the character's
  person.traverse((node) => {
    if (node !== person) names.set(node.name, THREE.PropertyBinding.sanitizeNodeName(node.userData.name ?? node.name));
  });
  figure.updateMatrixWorld(true);
  const scale = new THREE.Vector3();
  const tracks = [];
  for (const track of motionGltf.animations[0].tracks) {
    const dot = track.name.lastIndexOf(".");
    const name = names.get(track.name.slice(0, dot));
    const property = track.name.slice(dot + 1);
    const target = name && figure.getObjectByName(name);
    if (!target) continue;
    const renamed = track.clone();
    renamed.name = `${name}.${property}`;
    if (property === "position" && target.parent) {
      target.parent.getWorldScale(scale);
      renamed.values = renamed.values.map((value) => value / scale.x);
    }
    tracks.push(renamed);
  }
  return new THREE.AnimationClip(personName, motionGltf.animations[0].duration, tracks);
}

export function personNames(motionGltf) {
  return motionGltf.scene.children.map((node) => node.name).filter((name) => /^person_\d+$/.test(name));
}
