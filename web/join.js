// The join form: goes to /room/{room} with name and token in the fragment,
// which browsers never send to a server (and the form never submits).
const form = document.getElementById('join');
form.addEventListener('submit', (e) => {
  e.preventDefault();
  const room = document.getElementById('room').value.trim();
  if (!/^[A-Za-z0-9._-]{1,64}$/.test(room)) return;
  const frag = new URLSearchParams();
  const name = document.getElementById('name').value.trim();
  const token = document.getElementById('token').value.trim();
  if (name) frag.set('name', name);
  if (token) frag.set('token', token);
  const f = frag.toString();
  location.assign(`/room/${encodeURIComponent(room)}${f ? `#${f}` : ''}`);
});
